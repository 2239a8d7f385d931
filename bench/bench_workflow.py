"""The whole demo as `make report` runs it: wall time against the 20-minute budget, and the
time, CPU and memory of every rule (Snakemake's per-job benchmark files).

With ``--run`` the workflow (Snakefile, workflow/, scripts/, profiles/, config/) is copied into
a fresh temporary directory and ``snakemake -j2 results/report.html`` runs there from nothing:
render, clips, dataset, training, enhancement, metrics, report. Without it, the benchmark
files of an earlier run in ``--dir`` (default: this checkout) are summarised. Prints a table
per rule (jobs, summed and longest job wall time, CPU time, peak RSS, share of all job time)
and, for a run, its wall time; last line: figure, peer (the budget), ratio.

    .venv/bin/python bench/bench_workflow.py --run [--jobs 2] [--keep DIR]
    .venv/bin/python bench/bench_workflow.py [--dir .]
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from marinesnow.report.provenance import BENCHMARKS, rule_runtimes

REPO = Path(__file__).resolve().parents[1]
BUDGET_S = 20 * 60.0
COPY = ["Snakefile", "workflow", "scripts", "profiles", "config"]


def run_demo(dest: Path, jobs: int) -> float:
    dest.mkdir(parents=True, exist_ok=True)
    for name in COPY:
        src = REPO / name
        if src.is_dir():
            shutil.copytree(src, dest / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(src, dest / name)
    snakemake = Path(sys.executable).with_name("snakemake")
    t0 = time.perf_counter()
    r = subprocess.run([str(snakemake), f"-j{jobs}", "results/report.html"], cwd=dest,
                       capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        sys.exit(f"bench_workflow: snakemake failed ({r.returncode}):\n{r.stderr[-3000:]}")
    return wall


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", action="store_true", help="run the demo from nothing in a temporary copy")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--keep", type=Path, help="run in this directory (kept) instead of a temporary one")
    ap.add_argument("--dir", type=Path, default=REPO, help="summarise the benchmark files of this run")
    args = ap.parse_args()

    wall = None
    if args.run:
        tmp = None
        if args.keep is None:
            tmp = tempfile.TemporaryDirectory(prefix="bench_workflow_")
            where = Path(tmp.name) / "repo"
        else:
            where = args.keep
        print(f"running snakemake -j{args.jobs} results/report.html in {where} ...", flush=True)
        wall = run_demo(where, args.jobs)
        rules = rule_runtimes(where / BENCHMARKS)
        if tmp is not None:
            tmp.cleanup()
    else:
        rules = rule_runtimes(args.dir / BENCHMARKS)
        if not rules:
            sys.exit(f"bench_workflow: no benchmark files under {args.dir / BENCHMARKS} (run the workflow, or --run)")

    total_job = sum(r["wall_s"] for r in rules)
    print(f"\n{'rule':<16}{'jobs':>5}{'wall s':>10}{'longest s':>11}{'CPU s':>9}{'peak RSS MB':>13}{'share':>8}")
    for r in rules:
        print(f"{r['rule']:<16}{r['jobs']:>5}{r['wall_s']:>10.1f}{r['max_wall_s']:>11.1f}{r['cpu_s']:>9.1f}"
              f"{r['max_rss_mb']:>13,.0f}{r['wall_s'] / total_job:>8.1%}")
    print(f"{'all jobs':<16}{sum(r['jobs'] for r in rules):>5}{total_job:>10.1f}")
    if wall is not None:
        print(f"\nworkflow wall time {wall:.1f} s with -j{args.jobs} (job time / wall = {total_job / wall:.2f} "
              f"jobs in parallel on average)")
        print(f"figure: demo workflow wall time; peer: the 20 min budget; ratio {wall / BUDGET_S:.3f}")


if __name__ == "__main__":
    main()
