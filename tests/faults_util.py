"""The fault-injection harness shared by tests/test_faults.py and tests/test_faults_stages.py:
run a command once uninterrupted, then kill it (SIGKILL, SIGTERM) at a random point, check what
is left, rerun it and compare with the uninterrupted run. Set MARINESNOW_FAULT_TABLE=FILE to
collect the table command / signal / outputs checked / leaked files / identical rerun."""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

CLI = [sys.executable, "-m", "marinesnow.cli"]
SNAKEMAKE = str(Path(sys.executable).with_name("snakemake"))
#: what differs between two correct runs: wall-clock figures, nothing else
VOLATILE = {"seconds", "fps_processed", "timings_s", "time_total_s", "time_s", "train_seconds",
            "median_samples_per_s", "samples_per_s"}
#: the report's "Generated YYYY-MM-DD HH:MM UTC" line
_GENERATED = re.compile(rb"Generated \d{4}-\d\d-\d\d \d\d:\d\d UTC")


def _strip(d):
    """``d`` without its wall-clock entries (any depth)."""
    if isinstance(d, dict):
        return {k: _strip(v) for k, v in d.items() if k not in VOLATILE and not str(k).startswith("time")}
    if isinstance(d, list | tuple):
        return [_strip(v) for v in d]
    return d


def _torch_digest(path: Path) -> str:
    """A model file or checkpoint: every tensor's bytes and every other value, wall-clock figures
    stripped (``torch.save`` bytes carry ``meta.train_seconds``)."""
    import torch

    h = hashlib.sha256()

    def walk(x, key=""):
        if isinstance(x, torch.Tensor):
            h.update(f"{key}:{x.dtype}:{tuple(x.shape)}".encode())
            h.update(x.detach().cpu().contiguous().view(-1).view(torch.uint8).numpy().tobytes())
        elif isinstance(x, dict):
            for k in sorted(x, key=str):
                if k not in VOLATILE and not str(k).startswith("time"):
                    walk(x[k], f"{key}/{k}")
        elif isinstance(x, list | tuple):
            for i, v in enumerate(x):
                walk(v, f"{key}[{i}]")
        else:
            h.update(f"{key}={x!r}".encode())

    walk(torch.load(path, map_location="cpu", weights_only=True))
    return "torch " + h.hexdigest()


def _digest(path: Path) -> str:
    if path.suffix == ".mp4":
        # H.264 previews are not byte-identical from run to run (x264 under load, even with one
        # thread; the lossless FFV1 outputs are): a complete preview is one with every frame
        import av
        with av.open(str(path)) as c:
            return f"h264 preview, {sum(1 for _ in c.decode(video=0))} frames"
    if path.suffix == ".json":
        return hashlib.sha256(json.dumps(_strip(json.loads(path.read_text())), sort_keys=True).encode()).hexdigest()
    if path.suffix == ".pt":
        return _torch_digest(path)
    if path.suffix == ".csv":  # training logs: samples_per_s is a rate
        rows = list(csv.DictReader(io.StringIO(path.read_text())))
        return hashlib.sha256(json.dumps([_strip(r) for r in rows]).encode()).hexdigest()
    if path.suffix == ".html":  # the report: its minute of generation
        return hashlib.sha256(_GENERATED.sub(b"Generated", path.read_bytes())).hexdigest()
    return hashlib.sha256(path.read_bytes()).hexdigest()


def snapshot(folder: Path) -> dict[str, str]:
    """Relative path -> content digest of every file under ``folder`` (logs and benchmarks,
    which hold times, and Snakemake's own store excluded)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder).as_posix()
        if p.name.startswith(".") and ".tmp" in p.name:
            continue  # temporary files: counted by temp_files
        if p.is_file() and not rel.startswith((".snakemake", "results/logs", "results/benchmarks")):
            out[rel] = _digest(p)
    return out


def temp_files(folder: Path) -> list[str]:
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob(".*.tmp*"))


def record(row: dict) -> None:
    table = os.environ.get("MARINESNOW_FAULT_TABLE")
    if table:
        with open(table, "a") as f:
            f.write(json.dumps(row) + "\n")


def kill_and_rerun(name: str, argv: list[str], out_dir: Path, cwd: Path, seed: int,
                   fresh=lambda: None, rerun_argv: list[str] | None = None, resume_state: tuple[str, ...] = (),
                   kill_when: str | None = None, kill_fraction: tuple[float, float] = (0.0, 0.1)) -> None:
    """Reference run, then per signal: start, kill the process group at a random time within the
    reference run's duration, check, rerun, check.

    ``resume_state``: path prefixes of what an interrupted run keeps to resume from (training
    checkpoints): after the kill they may hold an earlier point of the run, but each file is
    whole (its digest reads it: a truncated checkpoint fails to load); after the rerun they must
    equal the uninterrupted run's like everything else. ``kill_when``: a glob under ``out_dir``
    whose first match, instead of the first temporary file, arms the SIGKILL (a training's first
    checkpoint: the kill then falls where the rerun resumes). ``kill_fraction``: the range of the
    SIGKILL's delay after that, as fractions of the uninterrupted run's duration (narrower for a
    command whose write is a small part of its run)."""
    fresh()
    t0 = time.monotonic()
    subprocess.run(argv, cwd=cwd, check=True, capture_output=True, start_new_session=True)
    duration = time.monotonic() - t0
    reference = snapshot(out_dir)
    assert reference and not temp_files(out_dir)
    rng = random.Random(seed)
    for sig in (signal.SIGKILL, signal.SIGTERM):
        fresh()
        p = subprocess.Popen(argv, cwd=cwd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             start_new_session=True)
        # half the kills at a random time, half while the outputs are being written
        start = time.monotonic()
        if sig == signal.SIGKILL:
            armed = (lambda: list(out_dir.glob(kill_when))) if kill_when else (lambda: temp_files(out_dir))
            while p.poll() is None and not armed() and time.monotonic() - start < 2 * duration + 30:
                time.sleep(0.01)
            time.sleep(rng.uniform(*kill_fraction) * duration)
        else:
            time.sleep(rng.uniform(0.2, 0.9) * duration)
        delay = time.monotonic() - start
        finished_first = p.poll() is not None
        if not finished_first:
            os.killpg(p.pid, sig)
        p.wait(timeout=120)
        time.sleep(0.5)  # a killed group's stragglers
        after = snapshot(out_dir)
        partial = {k: v for k, v in after.items() if k in reference and v != reference[k]
                   and not k.startswith(resume_state)}
        assert not partial, f"{name} {sig.name}: incomplete final outputs {sorted(partial)}"
        leaked_after_kill = temp_files(out_dir)
        subprocess.run(rerun_argv or argv, cwd=cwd, check=True, capture_output=True, start_new_session=True)
        leaked = temp_files(out_dir)
        rerun = snapshot(out_dir)
        identical = rerun == reference
        record({"command": name, "signal": sig.name, "delay_s": round(delay, 2), "finished_before_signal":
                finished_first, "outputs_checked": len(reference), "temps_after_kill": len(leaked_after_kill),
                "resume_files_after_kill": sum(k.startswith(resume_state) for k in after) if resume_state else None,
                "leaked_after_rerun": len(leaked), "identical_rerun": identical})
        assert not leaked, f"{name} {sig.name}: temporary files left after the rerun: {leaked}"
        assert identical, f"{name} {sig.name}: the rerun differs: " \
                          f"{sorted(k for k in set(rerun) | set(reference) if rerun.get(k) != reference.get(k))}"


def clear(folder: Path):
    """A ``fresh`` for :func:`kill_and_rerun`: ``folder`` emptied before each run."""
    def fresh():
        shutil.rmtree(folder, ignore_errors=True)
        folder.mkdir(parents=True)
    return fresh


def kill_rule(work: Path, stage: str, target: str, outputs: list[str], seed: int, out_dir: Path | None = None,
              resume_state: tuple[str, ...] = (), kill_when: str | None = None) -> None:
    """:func:`kill_and_rerun` for the Snakemake job that makes ``target`` in the workflow copy
    ``work``: ``outputs`` (files or folders) removed before each run, the rerun unlocks first
    (a killed Snakemake leaves its lock) and reruns incomplete jobs."""

    def fresh():
        for o in outputs:
            p = work / o
            shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
        subprocess.run([SNAKEMAKE, "--unlock"], cwd=work, capture_output=True)

    run = [SNAKEMAKE, "-j1", "--rerun-incomplete", target]
    kill_and_rerun(f"snakemake rule {stage}", run, out_dir or work / Path(outputs[0]).parent, work, seed, fresh,
                   rerun_argv=["sh", "-c", f"{SNAKEMAKE} --unlock >/dev/null 2>&1; {' '.join(run)}"],
                   resume_state=resume_state, kill_when=kill_when)


def make_snow_video(path: Path, n: int = 120, h: int = 120, w: int = 160) -> Path:
    """A static background with bright specks drifting through it (lossless, 10 fps)."""
    import numpy as np

    from marinesnow.clips.video import write_video

    rng = np.random.default_rng(0)
    bg = rng.integers(40, 90, (h, w, 3), dtype=np.uint8)
    frames = []
    for _ in range(n):
        f = bg.copy()
        ys, xs = rng.integers(0, h, 30), rng.integers(0, w, 30)
        f[ys, xs] = 250
        frames.append(f)
    write_video(path, frames, 10)
    return path
