"""The dataset stage in the real workflow: snow clip -> masks, clean clips -> stores, manifest,
report section, materialized PNG pairs, on small generated recordings."""

from __future__ import annotations

import json
import sys
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np
import pyarrow.parquet as pq
import pytest
from workflow_util import copy_workflow, snakemake

from marinesnow.clips import video
from marinesnow.dataset.pairs import PairDataset

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "masks"))  # the masks tests' synthetic scene
from test_masks import make_scene  # noqa: E402

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("dswf")
    frames, _, _ = make_scene(n=30, h=64, w=128, seed=4)
    video.write_video(root / "hover.mkv", frames, Fraction(10))
    rng = np.random.default_rng(1)
    tex = cv2.GaussianBlur(rng.uniform(40, 200, (72, 400, 3)).astype(np.float32), (0, 0), 2)
    video.write_video(root / "survey.mkv", (tex[:, 2 * t:2 * t + 112].astype(np.uint8) for t in range(120)),
                      Fraction(10))
    config = {
        "recordings": {"survey": {"path": str(root / "survey.mkv")}, "hover": {"path": str(root / "hover.mkv")}},
        "clean_clips": {"sa": {"recording": "survey", "start": 0, "end": 6},
                        "sb": {"recording": "survey", "start": 6, "end": 12}},
        "snow_clips": {"ha": {"recording": "hover", "start": 0, "end": 3, "patches": "auto"}},
        "clips": {"preview": False},
        "masks": {"patch_size": [40, 32], "max_patches": 2, "memory_mb": 64, "snow_threshold": 20,
                  "auto": {"scale": 2, "stride": 8, "delta": 15}},
        "dataset": {"splits": {"train": {"sequences": 3, "length": 12}, "test": {"sequences": 2, "length": 10}},
                    "holdout": {"clean": ["sb"]}, "augment": {"crop": 24}, "report_examples": 2},
        # the report has a training section whenever a dataset exists: train for two steps
        "train": {"preset": "tiny", "steps": 2, "epochs": None, "batch_size": 1, "val_every": 2,
                  "val_items": 2, "checkpoint_every": 2, "threads": 1},
    }
    return copy_workflow(root / "repo", config)


def test_dataset_stage_end_to_end(workdir):
    snakemake(workdir, "-j2", "results/report.html", "results/dataset/pairs/test")
    res = workdir / "results"
    summary = json.loads((res / "dataset/summary.json").read_text())
    assert summary["splits"]["train"]["pairs"] == 36 and summary["splits"]["test"]["pairs"] == 20
    assert summary["splits"]["test"]["clean_clips"] == ["sb"] and summary["disjoint"]["clean"]
    info = json.loads((res / "masks/ha/info.json").read_text())
    assert info["selection"] == "auto" and 1 <= len(info["patches"]) <= 2 and info["candidates"]
    masks = np.load(res / "masks/ha/masks.npy", mmap_mode="r")
    assert masks.dtype == np.int16 and masks.shape[1:] == (30, 32, 40, 3)
    store = np.load(res / "store/clean/sa.npy", mmap_mode="r")
    assert np.array_equal(store, video.read_video(res / "clips/clean/sa.mkv"))
    assert pq.read_table(res / "dataset/manifest.parquet").num_rows == 56
    # the training Dataset opens what the workflow built
    ds = PairDataset.from_summary(res / "dataset/summary.json", split="train", root=workdir, crop=24)
    snowy, clean = ds[5]
    assert tuple(snowy.shape) == (5, 3, 24, 24) and tuple(clean.shape) == (3, 24, 24)
    # materialized PNGs: one snowy and one clean per test pair, plus the index
    pairs = res / "dataset/pairs/test"
    assert len(list(pairs.glob("*/snowy/*.png"))) == len(list(pairs.glob("*/clean/*.png"))) == 20
    assert len((pairs / "pairs.csv").read_text().splitlines()) == 21
    report = (res / "report.html").read_text()
    assert 'id="dataset"' in report and "Fig. 2" in report and ">ha/p0<" in report
    assert 'id="train"' in report and (res / "train" / "model.pt").exists()
    assert report.count('src="data:image/png;base64,') >= 6
