"""Fault injection (issue 15), the stages test_faults.py does not cover: the commands train,
materialize and simulate, and one Snakemake rule each of the dataset (frame_store), train,
simulate and report stages, killed at a random point by SIGKILL and SIGTERM (the harness:
faults_util.py). No final output may exist unless complete, the rerun leaves no temporary file,
and it writes what an uninterrupted run writes: for training, the same weights, optimizer and
RNG states in every checkpoint and the same loss curve (the rerun resumes the killed run's
checkpoints), wall-clock figures aside."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from conftest import make_h264
from faults_util import CLI, clear, kill_and_rerun, kill_rule, make_snow_video

pytestmark = pytest.mark.slow

#: a recording rendered in a second or two (12 frames)
SIM = {"width": 96, "height": 64, "duration_s": 1.2, "max_range_m": 5.0, "depth_every": 2, "start_x_m": 34,
       "snow": {"density_per_m3": 600}}


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    """A workflow copy with every stage at toy scale (two clean clips, one snow clip with a fixed
    patch, one evaluation sequence, a rendered recording, 6 training steps), built once."""
    sys.path.insert(0, str(Path(__file__).parent / "workflow"))
    from workflow_util import TINY, copy_workflow, snakemake

    data = tmp_path_factory.mktemp("stages")
    make_h264(data / "rec.mp4", 260, gop_s=2.0, h=96, w=128)
    make_snow_video(data / "snow.mkv", n=110, h=96, w=128)
    config = {
        "seed": 0,
        "simulate": {"out_dir": "resources/demo", "recordings": {"sim": SIM}},
        "recordings": {"rec": {"path": str(data / "rec.mp4")}, "snow": {"path": str(data / "snow.mkv")}},
        "clean_clips": {"ca": {"recording": "rec", "start": 0, "end": 4}, "cb": {"recording": "rec", "start": 4, "end": 8}},
        "snow_clips": {"s": {"recording": "snow", "start": 0, "end": 10, "patches": [[8, 8, 64, 48]]}},
        "eval_sequences": {"e": {"recording": "rec", "start": 20, "end": 24}},
        "clips": {"preview": False},
        # more training pairs than training needs: materialize writes long enough to be killed mid-way
        "dataset": {**TINY["dataset"], "splits": {"train": {"sequences": 60, "length": 10},
                                                  "test": {"sequences": 1, "length": 8}}},
        "train": {**TINY["train"], "steps": 6},
        "enhance": {"methods": {"none": {}}, "preview": False, "stills": 1},
        "metrics": TINY["metrics"],
        "report": TINY["report"],
    }
    w = copy_workflow(data / "repo", config)
    snakemake(w, "-j1", "results/report.html", "resources/demo/sim/video.mkv")
    return w


def test_train_killed(work):
    out = work / "cli_train"
    kill_and_rerun("marinesnow train", CLI + ["train", "--dataset", "results/dataset/summary.json", "--out", str(out),
                                              "--config", "config/config.yaml", "--checkpoint-every", "1",
                                              "--resume-auto", "-q"], out, work, 21, clear(out),
                   resume_state=("checkpoints/",), kill_when="checkpoints/step_*.pt")


def test_materialize_killed(work):
    out = work / "cli_pairs"
    argv = CLI + ["materialize", "--summary", "results/dataset/summary.json", "--split", "train", "--out",
                  str(out / "pairs"), "-q"]
    # materialize refuses a folder that is not empty (it may be the user's): a kill that came after
    # the rename leaves the complete output, and then the rerun is the user's: none
    rerun = ["sh", "-c", f'test -e "{out / "pairs"}" || exec "$@"', "sh", *argv]
    # its PNGs take a tenth of its run (the rest is starting Python and torch): killed within that
    kill_and_rerun("marinesnow materialize", argv, out, work, 22, clear(out), rerun_argv=rerun, kill_fraction=(0, 0.03))


def test_simulate_killed(work):
    out = work / "cli_sim"
    kill_and_rerun("marinesnow simulate", CLI + ["simulate", "--config", "config/config.yaml", "--out", str(out), "-q"],
                   out, work, 23, clear(out))


RULES = {  # stage: (target, the outputs its job writes, the folder compared, what arms the SIGKILL)
    "dataset (frame_store)": ("results/store/clean/ca.npy", ["results/store/clean/ca.npy"], "results/store", None),
    "train": ("results/train/model.pt", ["results/train"], "results/train", "checkpoints/step_*.pt"),
    "simulate": ("resources/demo/sim/video.mkv", ["resources/demo/sim"], "resources/demo", None),
    "report": ("results/report.html", ["results/report.html"], ".", None),
}


@pytest.mark.parametrize("stage", list(RULES))
def test_a_snakemake_rule_killed(work, stage):
    target, outputs, folder, kill_when = RULES[stage]
    kill_rule(work, stage, target, outputs, 30 + list(RULES).index(stage), out_dir=work / folder,
              resume_state=("checkpoints/",), kill_when=kill_when)
