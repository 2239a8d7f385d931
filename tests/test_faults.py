"""Fault injection (issue 15): the commands extract, enhance, masks and evaluate, and one
Snakemake rule each of the clips, masks, enhance and metrics stages, killed at a random point by
SIGKILL and SIGTERM (the harness: faults_util.py; train, materialize, simulate and the dataset,
train, simulate and report rules: test_faults_stages.py). After the kill no final output may
exist unless it is complete (identical to an uninterrupted run's); the rerun leaves no temporary
file and writes exactly what an uninterrupted run writes. A full disk (RLIMIT_FSIZE: writes fail with
EFBIG) gives one line and leaves nothing. Set MARINESNOW_FAULT_TABLE=FILE to collect the table
command / signal / outputs checked / leaked files / identical rerun."""

from __future__ import annotations

import resource
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import make_h264
from faults_util import CLI, clear, kill_and_rerun, kill_rule, make_snow_video, record

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def footage(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("faults")
    make_h264(root / "rec.mp4", 300, gop_s=2.0, h=120, w=160)
    return root


def test_extract_killed(footage):
    out = footage / "extract"
    kill_and_rerun("marinesnow extract", CLI + ["extract", str(footage / "rec.mp4"), "--start", "1", "--end", "28",
                                                "--out", str(out / "clip.mkv"), "--preview", str(out / "clip.mp4"),
                                                "-q"], out, footage, 1, clear(out))


def test_enhance_killed(footage):
    out = footage / "enhance"
    kill_and_rerun("marinesnow enhance", CLI + ["enhance", str(footage / "rec.mp4"), "--method", "median_temporal",
                                                "--set", "frames=3", "--out", str(out / "e.mkv"), "--stills", "2",
                                                "--preview", str(out / "e.mp4"), "-q"], out, footage, 2, clear(out))


def test_masks_killed(footage):
    clip = footage / "snowclip" / "s.mkv"
    if not clip.exists():
        make_snow_video(footage / "snow.mkv")
        subprocess.run(CLI + ["extract", str(footage / "snow.mkv"), "--start", "0", "--end", "12", "--out", str(clip),
                              "-q"], check=True, capture_output=True)
    out = footage / "masks"
    kill_and_rerun("marinesnow masks", CLI + ["masks", str(clip), "--patches", "8,8,64,48", "--out", str(out)],
                   out, footage, 3, clear(out))


def test_evaluate_killed(footage):
    out = footage / "evaluate"
    clip = footage / "eval" / "e.mkv"
    if not clip.exists():
        subprocess.run(CLI + ["extract", str(footage / "rec.mp4"), "--start", "0", "--end", "6", "--out", str(clip),
                              "-q"], check=True, capture_output=True)
    kill_and_rerun("marinesnow evaluate", CLI + ["evaluate", str(clip), "--out", str(out)], out, footage, 4,
                   clear(out))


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
    record({"command": f"marinesnow {command}", "signal": "RLIMIT_FSIZE 200 kB", "outputs_checked": 2,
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
    target, outputs = RULES[stage]
    kill_rule(workflow_copy, stage, target, outputs, 10 + list(RULES).index(stage),
              out_dir=workflow_copy / "results" / Path(outputs[0]).relative_to("results").parts[0])
