"""Report section: what produced this page (commit, config hash, package versions)."""

from __future__ import annotations

import subprocess
from importlib import metadata

from ..config import config_hash
from .layout import section, table

PACKAGES = ["marinesnow", "snakemake", "torch", "av", "opencv-python-headless", "numpy", "pandas",
            "pycolmap", "open3d-cpu", "dvc"]


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty", "--abbrev=12"],
                             capture_output=True, text=True, timeout=10)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def render(config: dict) -> str:
    versions = []
    for p in PACKAGES:
        try:
            versions.append((p, metadata.version(p)))
        except metadata.PackageNotFoundError:
            versions.append((p, "not installed"))
    rows = [("git commit", git_commit()), ("config sha256", config_hash(config)[:16])] + versions
    return section("Provenance", table(["what", "value"], rows, left=2), "provenance")
