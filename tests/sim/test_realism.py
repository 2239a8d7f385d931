"""The realism statistics: what moves against the scene is the snow, on a moving camera too."""

from __future__ import annotations

import cv2
import numpy as np

from marinesnow.sim import Recording, resolve_spec
from marinesnow.sim.realism import align, footage_statistics, moving_residual, moving_snow_statistics

# A survey (moving camera over a textured seabed) whose snow comes and goes quickly: the count
# per frame moves by several times within the 1.6 s.
GUSTY = {"width": 320, "height": 180, "duration_s": 1.6, "start_x_m": 34,
         "snow": {"density_per_m3": 600, "gusts": {"log_std": 0.8, "tau_s": 0.4}}}


def _slow_residual(frames, k, radius, slack):
    """The obvious version: per pixel, the median of the neighbours' values, then the largest
    such median within ``slack`` px (a square; edge pixels replicated), subtracted."""
    g = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY).astype(np.int64) for f in frames]
    others = [j for j in range(max(0, k - radius), min(len(g), k + radius + 1)) if j != k]
    H, W = g[0].shape
    med = np.zeros((H, W), np.int64)
    for y in range(H):
        for x in range(W):
            med[y, x] = int(np.median([g[j][y, x] for j in others]))  # uint8 median: truncated
    out = np.zeros((H, W), np.int64)
    for y in range(H):
        for x in range(W):
            span = range(-slack, slack + 1)
            nb = [med[min(max(y + dy, 0), H - 1), min(max(x + dx, 0), W - 1)] for dy in span for dx in span]
            out[y, x] = g[k][y, x] - max(nb)
    return out


def test_moving_residual_matches_the_slow_reference():
    rng = np.random.default_rng(5)
    frames = [rng.integers(0, 256, (9, 11, 3)).astype(np.uint8) for _ in range(6)]
    for k, radius, slack in ((0, 2, 1), (2, 2, 1), (5, 1, 2), (3, 3, 1), (1, 2, 0)):
        fast, valid = moving_residual(frames, k, radius, aligned=False, slack=slack)
        assert valid.all()
        assert np.array_equal(fast.astype(np.int64), _slow_residual(frames, k, radius, slack)), (k, radius, slack)


def test_align_undoes_a_camera_shift_and_keeps_a_static_view():
    rng = np.random.default_rng(1)
    base = cv2.GaussianBlur(rng.integers(0, 256, (140, 200)).astype(np.uint8), (0, 0), 1.5)
    base = cv2.normalize(base, None, 0, 255, cv2.NORM_MINMAX)
    M = np.float32([[1, 0, 4.0], [0, 1, -3.0]])
    moved = cv2.warpAffine(base, M, (200, 140), borderMode=cv2.BORDER_REFLECT)
    warped, valid = align(base, moved)
    inner = valid.astype(bool)
    inner[:10], inner[-10:], inner[:, :10], inner[:, -10:] = False, False, False, False
    assert inner.sum() > 0.7 * inner.size
    before = np.abs(moved.astype(int) - base.astype(int))[inner].mean()
    after = np.abs(warped.astype(int) - base.astype(int))[inner].mean()
    assert after < 0.15 * before, (before, after)
    # a static camera: sensor noise alone is no motion, the frame comes back as it is
    noisy = np.clip(base.astype(int) + rng.integers(-3, 4, base.shape), 0, 255).astype(np.uint8)
    same, valid = align(base, noisy)
    assert same is noisy and valid.all()


def test_moving_particles_track_the_simulators_truth_and_ignore_the_seabed():
    frames = list(Recording(resolve_spec(GUSTY)).frames())
    truth = np.array([int((f.particles[:, 5] >= 12 / 255).sum()) for f in frames])
    assert truth.max() > 3 * truth.min() > 0  # the gusts move the count
    moving = moving_snow_statistics([f.snowy for f in frames], threshold=12)["particles"]
    r = np.corrcoef(truth, moving)[0, 1]
    assert r >= 0.8, (r, truth, moving)
    assert 0.5 * truth.mean() < moving.mean() < 1.5 * truth.mean(), (truth, moving)
    # the clean twin: the seabed's texture moves with the camera, so almost nothing is left ...
    clean = [f.clean for f in frames]
    still = moving_snow_statistics(clean, threshold=12)["particles"]
    assert still.mean() < 0.1 * truth.mean(), still
    # ... where the top-hat counts the bed's bright specks as snow (why this statistic exists)
    assert footage_statistics(clean, threshold=12)["particles"].mean() > 20 * max(still.mean(), 1)


def test_the_dense_refinement_takes_up_the_parallax_of_a_demo_size_survey():
    # the demo's survey_lowsnow stretch (pipeline and relief near the camera) at its own 640x360,
    # without snow: one homography leaves many blobs of parallax, the dense flow few
    spec = {"start_x_m": 0, "path_seed": 1, "duration_s": 1.0, "snow": {"density_per_m3": 0}}
    clean = [f.clean for f in Recording(resolve_spec(spec)).frames(0, 9)]
    inner = range(2, 7)  # frames with two neighbours on each side
    refined = moving_snow_statistics(clean)["particles"][2:7]
    plain = [_count(*_homography_only(clean, k)) for k in inner]
    # (measured: 58-218 blobs per frame with the homography alone, 13-22 refined)
    assert np.mean(refined) < 25 and np.mean(plain) > 4 * max(np.mean(refined), 1), (plain, refined)


def _count(resid, valid, threshold=12):
    mask = ((resid >= threshold) & (valid > 0)).astype(np.uint8)
    return cv2.connectedComponentsWithStats(mask, connectivity=8)[0] - 1


def _homography_only(frames, k):
    g = [cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) for f in frames]
    stack, valid = [], np.ones(g[k].shape, np.uint8)
    for j in (k - 2, k - 1, k + 1, k + 2):
        w, v = align(g[k], g[j], refine=False)
        stack.append(w)
        valid &= v
    bg = cv2.dilate(np.median(np.stack(stack), axis=0).astype(np.uint8), np.ones((3, 3), np.uint8))
    return g[k].astype(np.int16) - bg.astype(np.int16), valid
