"""Run the real workflow in a temporary copy of the repository's workflow files."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parents[2]
SNAKEMAKE = Path(sys.executable).with_name("snakemake")
WORKFLOW_FILES = ["Snakefile", "workflow", "profiles", "resources/weights"]  # the shipped weights are tracked

SIM = {"width": 160, "height": 96, "max_range_m": 6.0, "depth_every": 0}
# The whole pipeline at toy scale (three rendered recordings of a few seconds, 2 training steps):
# the DVC and SLURM tests run it.
TINY = {
    "seed": 0,
    "simulate": {"out_dir": "resources/demo", "recordings": {
        "survey": {**SIM, "path": "survey", "duration_s": 3, "start_x_m": 0, "path_seed": 1,
                   "snow": {"density_per_m3": 40, "seed": 11}},
        "hover": {**SIM, "path": "hover", "duration_s": 2, "start_x_m": 21,
                  "camera": {"altitude_m": 1.5, "heading_deg": 25, "pitch_deg": 40},
                  "snow": {"density_per_m3": 1000, "seed": 12}},
        "evalrec": {**SIM, "path": "survey", "duration_s": 1.6, "start_x_m": 34, "path_seed": 3, "depth_every": 2,
                    "snow": {"density_per_m3": 600, "seed": 13}},
    }},
    "recordings": {n: {"path": f"resources/demo/{n}/video.mkv"} for n in ("survey", "hover", "evalrec")},
    "clean_clips": {"ca": {"recording": "survey", "start": 0, "end": 1.5},
                    "cb": {"recording": "survey", "start": 1.5, "end": 3}},
    "snow_clips": {"ha": {"recording": "hover", "start": 0, "end": 2, "patches": "auto"}},
    "eval_sequences": {"ev": {"recording": "evalrec", "start": 0, "end": 1.6}},
    "clips": {"preview": False},
    "masks": {"patch_size": [48, 40], "max_patches": 1, "memory_mb": 64,
              "auto": {"scale": 2, "stride": 8, "max_moving": 0.2, "max_drift": 5.0}},
    "dataset": {"splits": {"train": {"sequences": 3, "length": 10}, "test": {"sequences": 1, "length": 8}},
                "holdout": {"clean": ["cb"]}, "augment": {"crop": 32}},
    "train": {"preset": "tiny", "steps": 2, "epochs": None, "batch_size": 1, "val_every": 2, "val_items": 1,
              "checkpoint_every": 2, "threads": 1},
    "enhance": {"methods": {"none": {}, "median_spatial": {"k": 3},
                            "bvimamba": {"kind": "model", "checkpoint": "results/train/model.pt",
                                         "tile": 64, "overlap": 8}},
                "preview": False, "stills": 1},
    "metrics": {"threads": 1, "sfm": {"stride": 2}, "dense": {"backend": "cpu"}},
    "report": {"thumbnails": 1},
}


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
