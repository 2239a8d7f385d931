"""Report section: what produced this page (commit, config hash, package versions, the time
and memory each rule took, from the ``benchmark:`` files Snakemake writes per job)."""

from __future__ import annotations

import csv
import subprocess
from importlib import metadata
from pathlib import Path

from ..config import config_hash
from .layout import fmt, section, table

#: Where the rules' ``benchmark:`` directives write: results/benchmarks/{rule}[/{wildcards}].tsv
BENCHMARKS = Path("results/benchmarks")

PACKAGES = ["marinesnow", "snakemake", "torch", "av", "opencv-python-headless", "numpy", "pandas",
            "pycolmap", "open3d-cpu", "dvc"]


def git_commit() -> str:
    try:
        out = subprocess.run(["git", "describe", "--always", "--dirty", "--abbrev=12"],
                             capture_output=True, text=True, timeout=10)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def rule_runtimes(root: str | Path = BENCHMARKS) -> list[dict]:
    """Per rule (the first path component under ``root``): jobs, summed and longest wall time
    (s), summed CPU time (s) and the largest peak RSS (MB), longest rules first."""
    root = Path(root)
    rules: dict[str, dict] = {}
    for f in sorted(root.rglob("*.tsv")) if root.is_dir() else []:
        rel = f.relative_to(root)
        name = rel.parts[0] if len(rel.parts) > 1 else rel.stem
        with open(f, newline="") as fh:
            for row in csv.DictReader(fh, delimiter="\t"):
                r = rules.setdefault(name, {"rule": name, "jobs": 0, "wall_s": 0.0, "max_wall_s": 0.0,
                                            "cpu_s": 0.0, "max_rss_mb": 0.0})
                wall = float(row["s"])
                r["jobs"] += 1
                r["wall_s"] += wall
                r["max_wall_s"] = max(r["max_wall_s"], wall)
                r["cpu_s"] += float(row.get("cpu_time") or 0)
                rss = row.get("max_rss")
                r["max_rss_mb"] = max(r["max_rss_mb"], float(rss) if rss not in (None, "", "NA", "-") else 0.0)
    return sorted(rules.values(), key=lambda r: -r["wall_s"])


def render(config: dict, benchmarks: str | Path = BENCHMARKS) -> str:
    versions = []
    for p in PACKAGES:
        try:
            versions.append((p, metadata.version(p)))
        except metadata.PackageNotFoundError:
            versions.append((p, "not installed"))
    rows = [("git commit", git_commit()), ("config sha256", config_hash(config)[:16])] + versions
    body = table(["what", "value"], rows, left=2)
    runtimes = rule_runtimes(benchmarks)
    if runtimes:
        total = sum(r["wall_s"] for r in runtimes)
        body += ("<h3>Time per rule</h3><p class=\"note\">From Snakemake's benchmark files "
                 f"(<code>{BENCHMARKS}/</code>) of the jobs that made these results; {total / 60:.1f} min "
                 "of job time in all (jobs run in parallel, so the wall time of the run is shorter). "
                 "The report rule itself is not included.</p>")
        body += table(["rule", "jobs", "wall time (s)", "longest job (s)", "CPU time (s)", "peak RSS (MB)"],
                      [(r["rule"], r["jobs"], fmt(r["wall_s"], "{:.1f}"), fmt(r["max_wall_s"], "{:.1f}"),
                        fmt(r["cpu_s"], "{:.1f}"), fmt(r["max_rss_mb"], "{:,.0f}")) for r in runtimes])
    return section("Provenance", body, "provenance")
