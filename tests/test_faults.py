"""Fault injection (issue 15): every CLI command that writes, and one Snakemake rule per stage,
killed at a random point by SIGKILL and SIGTERM. After the kill no final output may exist unless
it is complete (identical to an uninterrupted run's); the rerun leaves no temporary file and
writes exactly what an uninterrupted run writes. A full disk (RLIMIT_FSIZE: writes fail with
EFBIG) gives one line and leaves nothing. Set MARINESNOW_FAULT_TABLE=FILE to collect the table
command / signal / outputs checked / leaked files / identical rerun."""

from __future__ import annotations

import hashlib
import json
import os
import random
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import make_h264

pytestmark = pytest.mark.slow

CLI = [sys.executable, "-m", "marinesnow.cli"]
#: what differs between two correct runs: wall-clock figures, nothing else
VOLATILE = {"seconds", "fps_processed", "timings_s", "time_total_s", "time_s"}


def _digest(path: Path) -> str:
    if path.suffix == ".mp4":
        # H.264 previews are not byte-identical from run to run (x264 under load, even with one
        # thread; the lossless FFV1 outputs are): a complete preview is one with every frame
        import av
        with av.open(str(path)) as c:
            return f"h264 preview, {sum(1 for _ in c.decode(video=0))} frames"
    if path.suffix == ".json":
        def strip(d):
            if isinstance(d, dict):
                return {k: strip(v) for k, v in d.items() if k not in VOLATILE and not k.startswith("time")}
            return d
        return hashlib.sha256(json.dumps(strip(json.loads(path.read_text())), sort_keys=True).encode()).hexdigest()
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


def _record(row: dict) -> None:
    table = os.environ.get("MARINESNOW_FAULT_TABLE")
    if table:
        with open(table, "a") as f:
            f.write(json.dumps(row) + "\n")


def kill_and_rerun(name: str, argv: list[str], out_dir: Path, cwd: Path, seed: int,
                   fresh=lambda: None, rerun_argv: list[str] | None = None) -> None:
    """Reference run, then per signal: start, kill the process group at a random time within the
    reference run's duration, check, rerun, check."""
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
            while p.poll() is None and not temp_files(out_dir) and time.monotonic() - start < 2 * duration:
                time.sleep(0.01)
            time.sleep(rng.uniform(0.0, 0.1) * duration)
        else:
            time.sleep(rng.uniform(0.2, 0.9) * duration)
        delay = time.monotonic() - start
        finished_first = p.poll() is not None
        if not finished_first:
            os.killpg(p.pid, sig)
        p.wait(timeout=120)
        time.sleep(0.5)  # a killed group's stragglers
        after = snapshot(out_dir)
        partial = {k: v for k, v in after.items() if k in reference and v != reference[k]}
        assert not partial, f"{name} {sig.name}: incomplete final outputs {sorted(partial)}"
        leaked_after_kill = temp_files(out_dir)
        subprocess.run(rerun_argv or argv, cwd=cwd, check=True, capture_output=True, start_new_session=True)
        leaked = temp_files(out_dir)
        rerun = snapshot(out_dir)
        identical = rerun == reference
        _record({"command": name, "signal": sig.name, "delay_s": round(delay, 2), "finished_before_signal":
                 finished_first, "outputs_checked": len(reference), "temps_after_kill": len(leaked_after_kill),
                 "leaked_after_rerun": len(leaked), "identical_rerun": identical})
        assert not leaked, f"{name} {sig.name}: temporary files left after the rerun: {leaked}"
        assert identical, f"{name} {sig.name}: the rerun differs: " \
                          f"{sorted(k for k in set(rerun) | set(reference) if rerun.get(k) != reference.get(k))}"


@pytest.fixture(scope="module")
def footage(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("faults")
    make_h264(root / "rec.mp4", 300, gop_s=2.0, h=120, w=160)
    return root


def _clear(folder: Path):
    def fresh():
        import shutil
        shutil.rmtree(folder, ignore_errors=True)
        folder.mkdir(parents=True)
    return fresh


def test_extract_killed(footage):
    out = footage / "extract"
    kill_and_rerun("marinesnow extract", CLI + ["extract", str(footage / "rec.mp4"), "--start", "1", "--end", "28",
                                                "--out", str(out / "clip.mkv"), "--preview", str(out / "clip.mp4"),
                                                "-q"], out, footage, 1, _clear(out))


def test_enhance_killed(footage):
    out = footage / "enhance"
    kill_and_rerun("marinesnow enhance", CLI + ["enhance", str(footage / "rec.mp4"), "--method", "median_temporal",
                                                "--set", "frames=3", "--out", str(out / "e.mkv"), "--stills", "2",
                                                "--preview", str(out / "e.mp4"), "-q"], out, footage, 2, _clear(out))


def test_masks_killed(footage):
    clip = footage / "snowclip" / "s.mkv"
    if not clip.exists():  # a static background with bright specks drifting through it
        import numpy as np

        from marinesnow.clips.video import write_video

        rng = np.random.default_rng(0)
        bg = rng.integers(40, 90, (120, 160, 3), dtype=np.uint8)
        frames = []
        for _ in range(120):
            f = bg.copy()
            ys, xs = rng.integers(0, 120, 30), rng.integers(0, 160, 30)
            f[ys, xs] = 250
            frames.append(f)
        write_video(footage / "snow.mkv", frames, 10)
        subprocess.run(CLI + ["extract", str(footage / "snow.mkv"), "--start", "0", "--end", "12", "--out", str(clip),
                              "-q"], check=True, capture_output=True)
    out = footage / "masks"
    kill_and_rerun("marinesnow masks", CLI + ["masks", str(clip), "--patches", "8,8,64,48", "--out", str(out)],
                   out, footage, 3, _clear(out))


def test_evaluate_killed(footage):
    out = footage / "evaluate"
    clip = footage / "eval" / "e.mkv"
    if not clip.exists():
        subprocess.run(CLI + ["extract", str(footage / "rec.mp4"), "--start", "0", "--end", "6", "--out", str(clip),
                              "-q"], check=True, capture_output=True)
    kill_and_rerun("marinesnow evaluate", CLI + ["evaluate", str(clip), "--out", str(out)], out, footage, 4,
                   _clear(out))


def _fsize_limit(limit: int):
    def pre():
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails (EFBIG) instead of killing
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    return pre


@pytest.mark.parametrize("command", ["extract", "enhance"])
def test_a_full_disk_is_one_line_and_leaves_nothing(footage, tmp_path, command):
    out = tmp_path / "out.mkv"
    args = {"extract": ["extract", str(footage / "rec.mp4"), "--start", "0", "--end", "25"],
            "enhance": ["enhance", str(footage / "rec.mp4"), "--method", "none"]}[command]
    r = subprocess.run(CLI + args + ["--out", str(out), "-q"], capture_output=True, text=True,
                       preexec_fn=_fsize_limit(200_000))
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    _record({"command": f"marinesnow {command}", "signal": "RLIMIT_FSIZE 200 kB", "outputs_checked": 2,
             "leaked_after_rerun": len(list(tmp_path.iterdir())), "identical_rerun": None, "rc": r.returncode,
             "stderr": lines[-1] if lines else ""})
    assert r.returncode == 2 and len(lines) == 1 and str(out) in lines[0], r.stderr
    assert "too large" in lines[0].lower() or "no space" in lines[0].lower(), lines[0]
    assert list(tmp_path.iterdir()) == []


# ------------------------------------------------------------------ one Snakemake rule per stage


@pytest.fixture(scope="module")
def workflow_copy(tmp_path_factory, footage) -> Path:
    """A small workflow: a recording, a snow clip with a fixed patch, an evaluation sequence;
    everything up to the stage under test built once."""
    sys.path.insert(0, str(Path(__file__).parent / "workflow"))
    from workflow_util import copy_workflow, snakemake

    snow = footage / "snow.mkv"
    if not snow.exists():
        test_masks_killed(footage)
    config = {
        "recordings": {"rec": {"path": str(footage / "rec.mp4")}, "snow": {"path": str(snow)}},
        "snow_clips": {"s": {"recording": "snow", "start": 0, "end": 10, "patches": [[8, 8, 64, 48]]}},
        "eval_sequences": {"e": {"recording": "rec", "start": 0, "end": 8}},
        "clips": {"preview": True},
        "enhance": {"methods": {"none": {}, "median_temporal": {"k": 3, "frames": 3}}, "preview": False,
                    "stills": 1},
        "metrics": {"sfm": {"stride": 2}, "dense": {"backend": "cpu"}},
    }
    work = copy_workflow(tmp_path_factory.mktemp("wf") / "repo", config)
    snakemake(work, "-j1", "results/enhanced/none/e.mkv", "results/clips/snow/s.mkv")
    return work


RULES = {  # stage: (target, the outputs its job writes)
    "clips": ("results/clips/eval/e.mkv", ["results/clips/eval/e.mkv", "results/clips/eval/e.json",
                                          "results/clips/eval/e.preview.mp4"]),
    "masks": ("results/masks/s/masks.npy", ["results/masks/s"]),
    "enhance": ("results/enhanced/median_temporal/e.mkv", ["results/enhanced/median_temporal"]),
    "metrics": ("results/metrics/median_temporal/e/metrics.json", ["results/metrics/median_temporal"]),
}


@pytest.mark.parametrize("stage", list(RULES))
def test_a_snakemake_rule_killed(workflow_copy, stage):
    import shutil

    target, outputs = RULES[stage]
    work = workflow_copy
    snake = str(Path(sys.executable).with_name("snakemake"))

    def fresh():
        for o in outputs:
            p = work / o
            shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
        subprocess.run([snake, "--unlock"], cwd=work, capture_output=True)

    run = [snake, "-j1", "--rerun-incomplete", target]
    kill_and_rerun(f"snakemake rule {stage}", run, work / "results" / Path(outputs[0]).relative_to("results").parts[0],
                   work, 10 + list(RULES).index(stage), fresh,
                   rerun_argv=["sh", "-c", f"{snake} --unlock >/dev/null 2>&1; {' '.join(run)}"])
