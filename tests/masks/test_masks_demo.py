"""Masks on the demo hover recording (static camera, heavy snow) against the simulator's truth.

* the temporal median of each patch recovers the clean twin's background within sensor noise;
* the masks' particles per frame correlate (Pearson >= 0.8, within each mask and over every
  frame of every mask) with the simulator's visible particles in the patch (those at least as
  bright as the masks' snow threshold).

Within each mask, too, the count must follow the truth (Pearson >= 0.8): the demo's hover spec
has snow that comes in gusts (``snow.gusts``), so the true count per patch moves by a factor of
2-5 over the clip and dominates the counting error of connected components in crowded snow
(particles overlap and merge, or straddle the border: ~+-10 per frame). At steady snow the
true count varied by only +-10 too, and one patch gave r = 0.23 (0.38-0.83 on others); that is
why this check once had to be dropped. Each mask's mean count must also be within 25 % of its
truth (merging undercounts crowded snow by ~20 %).

Uses ``resources/demo/hover_heavysnow`` (``$MARINESNOW_DEMO/hover_heavysnow``) when the workflow
has rendered it; otherwise renders the configured spec (``simulate.recordings.hover_heavysnow``,
at most 15 s) into a temporary folder.
"""

from __future__ import annotations

import json
import os
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import yaml

from marinesnow.clips import video
from marinesnow.clips.extract import extract_clip
from marinesnow.clips.timecode import parse_time
from marinesnow.masks.snow import MaskSettings, build_masks

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]
NAME = "hover_heavysnow"
MAX_RENDER_S = 15.0


@pytest.fixture(scope="module")
def config() -> dict:
    return yaml.safe_load((REPO / "config" / "config.yaml").read_text())


@pytest.fixture(scope="module")
def hover(config, tmp_path_factory) -> Path:
    demo = Path(os.environ.get("MARINESNOW_DEMO", REPO / "resources" / "demo")) / NAME
    if all((demo / f).exists() for f in ("video.mkv", "video.mp4", "clean.mkv", "snow.npz")):
        return demo
    spec = ((config.get("simulate") or {}).get("recordings") or {}).get(NAME)
    if spec is None:
        pytest.skip(f"config.yaml has no simulate.recordings.{NAME} and resources/demo/{NAME} is absent")
    from marinesnow.sim.output import simulate_recording

    spec = dict(spec)
    spec["duration_s"] = min(float(spec.get("duration_s", 10.0)), MAX_RENDER_S)
    out = tmp_path_factory.mktemp("demo") / NAME
    simulate_recording(spec, out, NAME)
    return out


def test_hover_masks_match_the_simulators_truth(hover, config, tmp_path):
    clip_cfg = next(c for c in config["snow_clips"].values() if c["recording"] == NAME)
    # the file the pipeline reads: the delivered H.264 video.mp4 when the config says so
    source = hover / Path(config["recordings"][NAME]["path"]).name
    meta = json.loads((hover / "meta.json").read_text())
    fps = Fraction(str(meta["fps"]))
    start = parse_time(clip_cfg["start"])
    end = min(parse_time(clip_cfg["end"]), Fraction(meta["frame_count"]) / fps)
    # the clips stage's own extraction (unless the clip is the whole recording), then the masks stage
    clip = tmp_path / "clip.mkv"
    if start == 0 and end * fps >= meta["frame_count"]:
        clip = source
        info = video.probe(clip)
        side = {"frame_count": info.frame_count, "width": info.width, "height": info.height, "first_frame_index": 0}
    else:
        side = extract_clip(source, start, end, clip)
    settings = MaskSettings.from_config(config["masks"])
    info = build_masks(clip, side, clip_cfg.get("patches", "auto"), settings,
                       tmp_path / "masks.npy", tmp_path / "info.json", tmp_path / "median.npy", "hover")
    first, n = side["first_frame_index"], side["frame_count"]
    assert n >= 100, "the correlation needs a clip of at least 10 s"
    clean = video.read_video(hover / "clean.mkv", start, end).astype(np.float32)
    assert len(clean) == n
    background = np.median(clean, axis=0)
    noise = float(np.std(clean - clean.mean(axis=0)))  # the sensor noise (plus lamp flicker)
    medians = np.load(tmp_path / "median.npy")
    snow = np.load(hover / "snow.npz")
    parts = snow["particles"]  # rows: frame u v z radius_px diameter_mm contrast
    masks = np.load(tmp_path / "masks.npy", mmap_mode="r")
    assert masks.shape[:2] == (len(info["patches"]), n)
    all_ours, all_truth = [], []
    for p, patch in enumerate(info["patches"]):
        x, y, w, h = patch["box"]
        err = np.abs(medians[p] - background[y:y + h, x:x + w])
        # a lossy source (the delivered H.264) adds its own error, against the lossless clean twin
        # (~1.2 grey levels mean at crf 23: smoothing, 4:2:0 chroma): twice the tolerance there
        tol = 1.0 if source.suffix == ".mkv" else 2.5
        assert err.mean() < 0.2 * tol * noise and np.percentile(err, 99) <= tol * noise, (err.mean(), noise)
        truth = np.zeros(n)
        sel = ((parts[:, 0] >= first) & (parts[:, 0] < first + n) & (parts[:, 1] >= x) & (parts[:, 1] < x + w)
               & (parts[:, 2] >= y) & (parts[:, 2] < y + h) & (parts[:, 6] * 255 >= settings.snow_threshold))
        np.add.at(truth, parts[sel, 0].astype(int) - first, 1)
        ours = np.asarray(patch["stats"]["particles"], float)
        r = np.corrcoef(ours, truth)[0, 1]
        what = f"{patch['id']} {patch['box']}: Pearson {r:.3f}, ours {ours.mean():.1f}, truth {truth.mean():.1f}/frame"
        print(what)
        assert truth.max() >= 2 * max(truth.min(), 1), f"{what}: the truth must vary (gusts), {truth.min()}-{truth.max()}"
        assert r >= 0.8 and abs(ours.mean() - truth.mean()) <= 0.25 * truth.mean(), what
        all_ours.append(ours)
        all_truth.append(truth)
    r = np.corrcoef(np.concatenate(all_ours), np.concatenate(all_truth))[0, 1]
    assert r >= 0.8, f"Pearson {r:.3f} over {len(all_ours)} masks x {n} frames"
