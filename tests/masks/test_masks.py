"""Snow masks: the equation by hand, statistics against known particles, and the whole stage on
a small synthetic snowy clip (real FFV1 file) whose background and particles are known."""

from __future__ import annotations

import json
from fractions import Fraction

import cv2
import numpy as np
import pytest

from marinesnow.clips import video
from marinesnow.errors import UserError
from marinesnow.masks.patches import AutoSettings
from marinesnow.masks.snow import MaskSettings, build_masks, frame_statistics, snow_mask

NOISE = 2.0


def make_scene(n=41, h=64, w=128, seed=0, pan_right=False):
    """A static textured background, sensor noise and bright snow discs with known counts.

    Returns ``(frames (n, h, w, 3) uint8, background (h, w, 3) float, counts (n,))``.
    With ``pan_right`` the right half of the background moves 2 px per frame (not static).
    """
    rng = np.random.default_rng(seed)
    tex = cv2.GaussianBlur(rng.uniform(30, 170, (h, 3 * w, 3)).astype(np.float32), (0, 0), 3)
    tex = (tex - tex.mean()) * 2.5 + 100
    bg = tex[:, :w].copy()
    counts = rng.integers(1, 12, n)
    frames = np.empty((n, h, w, 3), np.uint8)
    for t in range(n):
        img = bg.copy()
        if pan_right:
            img[:, w // 2:] = tex[:, w // 2 + 2 * t: w + 2 * t]
        layer = np.zeros((h, w), np.uint8)
        placed = 0
        while placed < counts[t]:
            cx, cy, r = int(rng.integers(3, w - 3)), int(rng.integers(3, h - 3)), int(rng.integers(1, 3))
            if layer[max(cy - r - 2, 0):cy + r + 3, max(cx - r - 2, 0):cx + r + 3].any():
                continue  # keep particles apart so the count is unambiguous
            cv2.circle(layer, (cx, cy), r, 1, -1)
            placed += 1
        img = img + layer[:, :, None] * rng.uniform(60, 110) + rng.normal(0, NOISE, img.shape)
        frames[t] = np.clip(np.rint(img), 0, 255)
    return frames, bg, counts


def write_clip(tmp_path, frames, name="snow"):
    clip = tmp_path / f"{name}.mkv"
    video.write_video(clip, frames, Fraction(10))
    n, h, w = frames.shape[:3]
    return clip, {"frame_count": n, "width": w, "height": h, "fps": "10", "fps_float": 10.0}


SETTINGS = MaskSettings(patch_size=(40, 32), max_patches=3, mode="signed", memory_mb=64,
                        snow_threshold=20.0, min_particle_area=1,
                        auto=AutoSettings(scale=2, stride=8, delta=15.0, max_change=2.0, max_drift=3.0,
                                          max_moving=0.02, max_dark=0.01, min_snow=0.0005))


def test_snow_mask_by_hand():
    frame = np.array([[[10, 200, 0]], [[255, 0, 7]]], np.uint8)
    med = np.array([[[12, 100, 0]], [[5, 1, 7]]], np.int16)
    assert snow_mask(frame, med).tolist() == [[[-2, 100, 0]], [[250, -1, 0]]]
    assert snow_mask(frame, med, "positive").tolist() == [[[0, 100, 0]], [[250, 0, 0]]]
    assert snow_mask(frame, med).dtype == np.int16
    with pytest.raises(ValueError, match="mode"):
        snow_mask(frame, med, "absolute")


def test_frame_statistics_known_blobs():
    rng = np.random.default_rng(0)
    m = np.rint(rng.normal(0, 3, (40, 60, 3))).astype(np.int16)
    m[5:8, 5:8] = 100      # 9 px
    m[20, 30] = 100        # 1 px
    m[30:32, 50:54] = 80   # 8 px
    m[31, 10] = 100        # diagonal neighbours: one 8-connected particle
    m[32, 11] = 100
    frac, parts, leak = frame_statistics(m, threshold=20, min_area=1)
    assert parts == 4
    assert frac == pytest.approx(20 / (40 * 60))
    assert leak == pytest.approx(3.0, rel=0.15)  # the noise is all that is left
    assert frame_statistics(m, threshold=20, min_area=2)[1] == 3
    # a particle whose middle dips below the threshold (but not below half of it) stays one
    m2 = np.zeros((9, 9, 3), np.int16)
    m2[4, 2:7] = np.array([40, 40, 14, 40, 40])[:, None]
    assert frame_statistics(m2, threshold=20)[1] == 1
    m2[4, 4] = 8  # below half: two particles
    assert frame_statistics(m2, threshold=20)[1] == 2
    m2[:] = 0
    m2[2, 2] = 15  # above half but never above the threshold: noise, not a particle
    assert frame_statistics(m2, threshold=20)[1] == 0


def test_masks_recover_background_and_count_particles(tmp_path):
    frames, bg, counts = make_scene()
    clip, side = write_clip(tmp_path, frames)
    box = [8, 16, 104, 40]
    info = build_masks(clip, side, [box], SETTINGS, tmp_path / "m.npy", tmp_path / "m.json",
                       tmp_path / "med.npy", "snow_a")
    masks = np.load(tmp_path / "m.npy", mmap_mode="r")
    med = np.load(tmp_path / "med.npy")
    x, y, w, h = box
    assert masks.shape == (1, len(frames), h, w, 3) and masks.dtype == np.int16
    # The median is the background within the sensor noise (the snow is gone).
    err = np.abs(med[0] - bg[y:y + h, x:x + w])
    assert err.mean() < 0.6 * NOISE and np.percentile(err, 99) < 2.5 * NOISE
    # M_t = I_t - I_med, exactly, from the integer median.
    medint = np.floor(med[0] + 0.5).astype(np.int16)
    for t in (0, 17, 40):
        assert np.array_equal(masks[0, t], frames[t, y:y + h, x:x + w].astype(np.int16) - medint)
    # Particles per frame follow the true count of particles inside the patch.
    stats = info["patches"][0]["stats"]
    truth = []
    for t in range(len(frames)):
        d = frames[t, y:y + h, x:x + w].astype(np.float32) - bg[y:y + h, x:x + w]
        lab = cv2.connectedComponents((d.mean(axis=2) > 30).astype(np.uint8), connectivity=8)[0] - 1
        truth.append(lab)
    r = np.corrcoef(stats["particles"], truth)[0, 1]
    assert r >= 0.9, (r, stats["particles"][:10], truth[:10])
    assert 0 < stats["leakage_rms_mean"] < 2 * NOISE
    saved = json.loads((tmp_path / "m.json").read_text())
    assert saved["patches"][0]["box"] == box and saved["selection"] == "config"
    assert saved["patches"][0]["id"] == "snow_a/p0"


def test_streamed_median_under_a_small_budget_gives_the_same_masks(tmp_path):
    frames, _, _ = make_scene(n=41)
    clip, side = write_clip(tmp_path, frames)
    box = [[4, 4, 120, 56]]
    build_masks(clip, side, box, SETTINGS, tmp_path / "a.npy", tmp_path / "a.json", tmp_path / "am.npy", "c")
    small = MaskSettings(**{**SETTINGS.__dict__, "memory_mb": 1})  # 1 MiB < 2 x the 827 kB stack: streamed
    build_masks(clip, side, box, small, tmp_path / "b.npy", tmp_path / "b.json", tmp_path / "bm.npy", "c")
    assert np.array_equal(np.load(tmp_path / "a.npy"), np.load(tmp_path / "b.npy"))
    assert np.array_equal(np.load(tmp_path / "am.npy"), np.load(tmp_path / "bm.npy"))
    ref = np.median(frames[:, 4:60, 4:124], axis=0)
    assert np.array_equal(np.load(tmp_path / "bm.npy")[0], ref.astype(np.float32))
    # the middle way: the clip does not fit half the budget, the patch stacks do
    box = [[8, 8, 60, 40]]
    build_masks(clip, side, box, SETTINGS, tmp_path / "c.npy", tmp_path / "c.json", tmp_path / "cm.npy", "c")
    build_masks(clip, side, box, small, tmp_path / "d.npy", tmp_path / "d.json", tmp_path / "dm.npy", "c")
    assert np.array_equal(np.load(tmp_path / "c.npy"), np.load(tmp_path / "d.npy"))
    assert np.array_equal(np.load(tmp_path / "dm.npy")[0], np.median(frames[:, 8:48, 8:68], axis=0).astype(np.float32))


def test_positive_mode(tmp_path):
    frames, _, _ = make_scene(n=9)
    clip, side = write_clip(tmp_path, frames)
    s = MaskSettings(**{**SETTINGS.__dict__, "mode": "positive"})
    build_masks(clip, side, [[0, 0, 32, 32]], s, tmp_path / "m.npy", tmp_path / "m.json", tmp_path / "d.npy", "c")
    m = np.load(tmp_path / "m.npy")
    assert m.min() == 0 and m.max() > 50


def test_auto_picks_static_windows_only(tmp_path):
    frames, _, _ = make_scene(pan_right=True)
    clip, side = write_clip(tmp_path, frames)
    info = build_masks(clip, side, "auto", SETTINGS, tmp_path / "m.npy", tmp_path / "m.json",
                       tmp_path / "d.npy", "hover_x")
    boxes = [p["box"] for p in info["patches"]]
    assert info["selection"] == "auto" and 1 <= len(boxes) <= 3
    for x, _y, w, h in boxes:
        assert x + w <= 64 and (w, h) == (40, 32)  # left (static) half only
    for a in boxes:  # no overlaps
        for b in boxes:
            if a is not b:
                assert not (a[0] < b[0] + b[2] and b[0] < a[0] + a[2] and a[1] < b[1] + b[3] and b[1] < a[1] + a[3])
    cands = info["candidates"]
    assert len(cands) > len(boxes)
    moving = [c for c in cands if c["box"][0] >= 64]
    assert moving and not any(c["static"] for c in moving)
    assert all({"change", "drift", "moving", "dark", "snow", "static", "usable"} <= set(c) for c in cands)
    assert np.load(tmp_path / "m.npy").shape[0] == len(boxes)


def test_bad_boxes_have_clear_errors(tmp_path):
    frames, _, _ = make_scene(n=15, pan_right=True)
    clip, side = write_clip(tmp_path, frames)
    out = (tmp_path / "m.npy", tmp_path / "m.json", tmp_path / "d.npy")
    with pytest.raises(UserError, match=r"snow_clips\.hover_b\.patches\[1\]: box \[100, 0, 40, 32\] lies outside the 128x64 frame"):
        build_masks(clip, side, [[0, 0, 40, 32], [100, 0, 40, 32]], SETTINGS, *out, "hover_b")
    with pytest.raises(UserError, match=r"snow_clips\.hover_b\.patches\[0\]: box \[80, 16, 40, 32\] is not static: background moves"):
        build_masks(clip, side, [[80, 16, 40, 32]], SETTINGS, *out, "hover_b")
    with pytest.raises(UserError, match="share a size"):
        build_masks(clip, side, [[0, 0, 40, 32], [0, 32, 30, 32]], SETTINGS, *out, "hover_b")
    big = MaskSettings(**{**SETTINGS.__dict__, "patch_size": (200, 32)})
    with pytest.raises(UserError, match="larger than the 128x64 frame"):
        build_masks(clip, side, "auto", big, *out, "hover_b")
    assert not any(p.exists() for p in out)  # nothing half-written
