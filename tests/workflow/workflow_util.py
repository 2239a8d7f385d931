"""Run the real workflow in a temporary copy of the repository's workflow files."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[2]
SNAKEMAKE = Path(sys.executable).with_name("snakemake")
WORKFLOW_FILES = ["Snakefile", "workflow", "profiles"]


def copy_workflow(dest: Path, config: dict | None = None) -> Path:
    """Copy the workflow (not results/ or resources/) into ``dest``; write ``config`` if given."""
    dest.mkdir(parents=True, exist_ok=True)
    for name in WORKFLOW_FILES:
        src = REPO / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=shutil.ignore_patterns("__pycache__"))
        elif src.exists():
            shutil.copy2(src, dest / name)
    (dest / "config").mkdir(exist_ok=True)
    if config is None:
        shutil.copytree(REPO / "config", dest / "config", dirs_exist_ok=True)
    else:
        write_config(dest, config)
    return dest


def write_config(dest: Path, config: dict) -> None:
    (dest / "config" / "config.yaml").write_text(yaml.safe_dump(config, sort_keys=False))


def snakemake(workdir: Path, *args: str, check: bool = True, timeout: int = 1800) -> subprocess.CompletedProcess:
    r = subprocess.run([str(SNAKEMAKE), *args], cwd=workdir, capture_output=True, text=True, timeout=timeout)
    if check and r.returncode != 0:
        raise AssertionError(f"snakemake {' '.join(args)} failed ({r.returncode}):\n{r.stdout[-4000:]}\n{r.stderr[-6000:]}")
    return r


def planned_jobs(workdir: Path, target: str = "results/report.html", *args: str) -> dict[str, int]:
    """Rule name -> number of jobs that a dry run of ``target`` (with ``args``) would run."""
    r = snakemake(workdir, "-n", *args, target)
    return job_stats(r.stdout + "\n" + r.stderr)


def job_stats(output: str) -> dict[str, int]:
    """The "Job stats:" table of a Snakemake run's output, without the 'all' and 'total' rows."""
    lines = output.splitlines()
    counts: dict[str, int] = {}
    if "Job stats:" not in lines:
        return counts
    for line in lines[lines.index("Job stats:") + 3:]:  # skip the header and the dashes
        parts = line.split()
        if len(parts) != 2 or parts[0] == "total" or not parts[1].isdigit():
            break
        if parts[0] != "all":
            counts[parts[0]] = int(parts[1])
    return counts
