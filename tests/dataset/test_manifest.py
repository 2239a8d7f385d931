"""The manifest: deterministic bytes, rows consistent with the plan, the paper-scale dataset
built from clip metadata alone, and clear errors for impossible configurations."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
import yaml

from marinesnow.clips.timecode import parse_time
from marinesnow.dataset.compose import ClipMeta, mask_frame_index
from marinesnow.dataset.manifest import PAIR_SCHEMA, DatasetSpec, build_manifest, mask_id, plan_dataset
from marinesnow.errors import UserError

REPO = Path(__file__).resolve().parents[2]

CLEAN = [ClipMeta("a", 120, 160, 90), ClipMeta("b", 60, 160, 90), ClipMeta("c", 80, 200, 100)]
MASKS = [ClipMeta("s/p0", 50, 48, 40), ClipMeta("s/p1", 50, 48, 40), ClipMeta("t/p0", 20, 48, 40)]


def spec(seed=0, train=6, test=2, length=30, **kw):
    return DatasetSpec(seed, {"train": train, "test": test}, {"train": length, "test": length}, **kw)


def build(tmp, s, clean=CLEAN, masks=MASKS):
    tmp.mkdir(parents=True, exist_ok=True)
    return build_manifest(clean, masks, s, tmp / "manifest.parquet", tmp / "sequences.parquet", tmp / "summary.json")


def test_deterministic_bytes(tmp_path):
    s1 = build(tmp_path / "1", spec())
    s2 = build(tmp_path / "2", spec())
    for name in ("manifest.parquet", "sequences.parquet"):
        assert (tmp_path / "1" / name).read_bytes() == (tmp_path / "2" / name).read_bytes()
    assert s1["manifest"]["sha256"] == hashlib.sha256((tmp_path / "1" / "manifest.parquet").read_bytes()).hexdigest()
    assert s1["config_hash"] == s2["config_hash"]
    s3 = build(tmp_path / "3", spec(seed=1))
    assert s3["manifest"]["sha256"] != s1["manifest"]["sha256"] and s3["config_hash"] != s1["config_hash"]
    saved = json.loads((tmp_path / "1" / "summary.json").read_text())
    assert saved["pairs"] == 8 * 30 and saved["splits"]["train"]["sequences"] == 6


def test_rows_follow_the_plan(tmp_path):
    build(tmp_path, spec(continuation="pingpong"))
    pairs = pq.read_table(tmp_path / "manifest.parquet")
    seqs = pq.read_table(tmp_path / "sequences.parquet").to_pylist()
    assert pairs.schema.equals(PAIR_SCHEMA)
    rows = pairs.to_pylist()
    assert len(rows) == 8 * 30 and len(seqs) == 8
    clean = {c.id: c for c in CLEAN}
    masks = {m.id: m for m in MASKS}
    for q in seqs:
        mine = [r for r in rows if r["sequence"] == q["sequence"]]
        assert [r["frame"] for r in mine] == list(range(30))
        c, m = clean[q["clean_clip"]], masks[q["mask"]]
        for r in mine:
            assert (r["split"], r["clean_clip"], r["mask"], r["dx"], r["dy"]) == \
                   (q["split"], q["clean_clip"], q["mask"], q["dx"], q["dy"])
            assert r["clean_frame"] == q["clean_start"] + r["frame"] < c.frame_count
            assert r["mask_frame"] == mask_frame_index(r["frame"], q["mask_start"], m.frame_count, "pingpong")
            assert 0 <= r["mask_frame"] < m.frame_count
        assert 0 <= q["dx"] <= c.width - m.width and 0 <= q["dy"] <= c.height - m.height
        if m.frame_count < 30:  # shorter than the sequence: starts at 0 and ping-pongs
            assert q["mask_start"] == 0


def test_more_sequences_keep_the_first_ones():
    few = plan_dataset(CLEAN, MASKS, spec(train=4))
    more = plan_dataset(CLEAN, MASKS, spec(train=9))
    assert few[:4] == more[:4]
    assert [s for s, _ in more] == ["train"] * 9 + ["test"] * 2


def test_holdout_makes_splits_disjoint(tmp_path):
    s = build(tmp_path, spec(train=20, test=5, holdout_clean=("c",), holdout_masks=("t",)))
    assert s["splits"]["test"]["clean_clips"] == ["c"] and s["splits"]["test"]["masks"] == ["t/p0"]
    assert "c" not in s["splits"]["train"]["clean_clips"] and "t/p0" not in s["splits"]["train"]["masks"]
    assert s["disjoint"] == {"clean": True, "masks": True}


def test_impossible_configs_are_user_errors():
    with pytest.raises(UserError, match="holdout.clean.*'zzz' is not a clean clip"):
        plan_dataset(CLEAN, MASKS, spec(holdout_clean=("zzz",)))
    with pytest.raises(UserError, match="holdout.masks"):
        plan_dataset(CLEAN, MASKS, spec(holdout_masks=("nope",)))
    with pytest.raises(UserError, match="splits.train.*no clean clip has 200 frames"):
        plan_dataset(CLEAN, MASKS, spec(length=200))
    with pytest.raises(UserError, match="train split has no clean clips"):
        plan_dataset(CLEAN, MASKS, spec(holdout_clean=("a", "b", "c")))
    with pytest.raises(UserError, match="mask_continuation"):
        DatasetSpec.from_config({"mask_continuation": "bounce"}, 0)


# ----------------------------------------------------------------------------- paper scale

PAPER_FPS = 25            # the paper's footage, as config/paper.yaml describes it
PAPER_SIZE = (2048, 1080)


def paper_metadata(cfg):
    """Clip metadata as the clips stage would write it, from the config alone."""
    def frames(c):
        return math.ceil(parse_time(c["end"]) * PAPER_FPS) - math.ceil(parse_time(c["start"]) * PAPER_FPS)

    clean = [ClipMeta(cid, frames(c), *PAPER_SIZE) for cid, c in cfg["clean_clips"].items()]
    masks = []
    pw, ph = cfg["masks"]["patch_size"]
    for cid, c in cfg["snow_clips"].items():
        boxes = c["patches"] if c["patches"] != "auto" else [[0, 0, pw, ph]] * cfg["masks"]["max_patches"]
        masks += [ClipMeta(mask_id(cid, i), frames(c), b[2], b[3]) for i, b in enumerate(boxes)]
    return clean, masks


def test_paper_scale_manifest_from_metadata(tmp_path):
    cfg = yaml.safe_load((REPO / "config" / "paper.yaml").read_text())
    clean, masks = paper_metadata(cfg)
    s = DatasetSpec.from_config(cfg["dataset"], cfg["seed"])
    summary = build(tmp_path, s, clean, masks)
    assert summary["splits"]["train"]["sequences"] == 300
    assert summary["splits"]["test"]["sequences"] == 10
    assert summary["pairs"] >= 83_000 and summary["splits"]["train"]["pairs"] >= 83_000
    assert summary["splits"]["train"]["sizes"] == summary["splits"]["test"]["sizes"] == ["550x600"]
    assert summary["disjoint"] == {"clean": True, "masks": True}
    assert cfg["dataset"]["augment"]["crop"] == 512
    t = pq.read_table(tmp_path / "manifest.parquet")
    assert t.num_rows == summary["pairs"]
    nframes = {c.id: c.frame_count for c in clean} | {m.id: m.frame_count for m in masks}
    cf = t.column("clean_frame").to_numpy()
    mf = t.column("mask_frame").to_numpy()
    assert (cf >= 0).all() and (cf < np.array([nframes[c] for c in t.column("clean_clip").to_pylist()])).all()
    assert (mf >= 0).all() and (mf < np.array([nframes[m] for m in t.column("mask").to_pylist()])).all()
    assert (t.column("dx").to_numpy() <= 2048 - 550).all() and (t.column("dy").to_numpy() <= 1080 - 600).all()
