"""Temporal stability (the warping error on the static scene) against a per-pixel reference, and
on rendered geometry: the clean twin warps onto itself, jitter and flicker raise the error."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from marinesnow.metrics import stability
from marinesnow.metrics.gtfiles import load_ground_truth
from marinesnow.metrics.synthetic import render_sequence, write_recording


def _bilinear(img, x, y):
    x0, y0 = int(np.floor(x)), int(np.floor(y))
    fx, fy = x - x0, y - y0
    h, w = img.shape[:2]

    def at(yy, xx):
        return img[min(max(yy, 0), h - 1), min(max(xx, 0), w - 1)].astype(np.float64)

    return ((1 - fx) * (1 - fy) * at(y0, x0) + fx * (1 - fy) * at(y0, x0 + 1)
            + (1 - fx) * fy * at(y0 + 1, x0) + fx * fy * at(y0 + 1, x0 + 1))


def _reference(img_a, img_b, depth_a, K, pose_a, pose_b, snow_a, snow_b, depth_b):
    """The obvious per-pixel loop."""
    h, w = depth_a.shape
    total, n = 0.0, 0
    for y in range(h):
        for x in range(w):
            z = float(depth_a[y, x])
            if not (np.isfinite(z) and z > 0) or snow_a[y, x]:
                continue
            p_cam = z * np.linalg.solve(K, [x, y, 1.0])
            world = pose_a[:3, :3] @ p_cam + pose_a[:3, 3]
            q = pose_b[:3, :3].T @ (world - pose_b[:3, 3])
            if q[2] <= 1e-6:
                continue
            u, v = K[0, 0] * q[0] / q[2] + K[0, 2], K[1, 1] * q[1] / q[2] + K[1, 2]
            m = stability.MARGIN_PX
            if not (m <= u <= w - 1 - m and m <= v <= h - 1 - m):
                continue
            ui, vi = int(np.rint(u)), int(np.rint(v))
            if snow_b[vi, ui]:
                continue
            zb = depth_b[vi, ui]
            if np.isfinite(zb) and zb > 0 and q[2] > zb * (1 + stability.OCCLUSION_REL):
                continue
            total += np.abs(img_a[y, x].astype(np.float64) - _bilinear(img_b, u, v)).mean()
            n += 1
    return total / n, n


def _pose(rng, scale):
    from marinesnow.sim.camera import small_rotation

    p = np.eye(4)
    p[:3, :3] = small_rotation(*rng.normal(0, scale, 3))
    p[:3, 3] = rng.normal(0, scale, 3)
    return p


def test_warp_error_equals_a_per_pixel_reference():
    rng = np.random.default_rng(3)
    h, w = 24, 32
    K = np.array([[30.0, 0, 15.5], [0, 30.0, 11.5], [0, 0, 1]])
    for trial in range(3):
        img_a = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        img_b = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        depth_a = rng.uniform(0.5, 3.0, (h, w)).astype(np.float32)
        depth_a[rng.random((h, w)) < 0.1] = 0
        depth_a[rng.random((h, w)) < 0.05] = np.inf
        depth_b = rng.uniform(0.5, 3.0, (h, w)).astype(np.float32)
        snow_a, snow_b = rng.random((h, w)) < 0.1, rng.random((h, w)) < 0.1
        pose_a, pose_b = _pose(rng, 0.05), _pose(rng, 0.05)
        got = stability.warp_error(img_a, img_b, depth_a, K, pose_a, pose_b, snow_a, snow_b, depth_b)
        want = _reference(img_a, img_b, depth_a, K, pose_a, pose_b, snow_a, snow_b, depth_b)
        assert got[1] == want[1] > 100, trial
        assert got[0] == pytest.approx(want[0], abs=1e-3), trial


@pytest.fixture(scope="module")
def rendered():
    return render_sequence(4, 96, 64, seed=2, step=0.03)


def test_the_clean_render_warps_onto_its_next_frame(rendered):
    images, depths, poses, K = rendered
    clean = [stability.warp_error(images[i], images[i + 1], depths[i], K, poses[i], poses[i + 1])
             for i in range(3)]
    # the same geometry, wrong by one pixel or two frames apart: far worse than the true warp
    shifted = [stability.warp_error(images[i], np.roll(images[i + 1], 1, axis=1), depths[i], K, poses[i],
                                    poses[i + 1]) for i in range(3)]
    for (e, n), (s, _) in zip(clean, shifted):
        assert n > 0.5 * depths[0].size
        assert e < 0.5 * s


def test_jitter_and_flicker_raise_the_error(rendered):
    import cv2

    images, depths, poses, K = rendered
    base, _ = stability.warp_error(images[0], images[1], depths[0], K, poses[0], poses[1])
    half_px = cv2.warpAffine(images[1], np.float32([[1, 0, 0.5], [0, 1, 0.3]]), (96, 64),
                             borderMode=cv2.BORDER_REPLICATE)
    jitter, _ = stability.warp_error(images[0], half_px, depths[0], K, poses[0], poses[1])
    flicker, _ = stability.warp_error(images[0], np.clip(images[1].astype(int) + 8, 0, 255).astype(np.uint8),
                                      depths[0], K, poses[0], poses[1])
    assert jitter > base + 1.0
    assert flicker > base + 4.0


def test_temporal_stability_reads_the_recording_files(tmp_path):
    paths = write_recording(tmp_path / "rec", 6, 64, 48, fps=10, seed=4, snow=0, depth_every=2)
    images = list(render_sequence(6, 64, 48, seed=4)[0])
    gt = load_ground_truth(6, 0, Fraction(10), 64, 48, poses=paths["poses"], intrinsics=paths["intrinsics"],
                           depth=paths["depth"])
    frames = list(range(6))
    got = stability.temporal_stability(images, frames, gt, None)
    assert got["warp_pairs"] == 3  # depth at 0, 2, 4: pairs 0→1, 2→3, 4→5
    # the same frames with a one-pixel jitter every other frame are less stable
    jittered = [np.roll(im, i % 2, axis=1) for i, im in enumerate(images)]
    assert stability.temporal_stability(jittered, frames, gt, None)["warp_error"] > 1.5 * got["warp_error"]
    # snow regions covering everything leave nothing to measure; no depth gives nothing at all
    everything = [np.ones((48, 64), bool)] * 6
    assert stability.temporal_stability(images, frames, gt, everything) == {}
    assert stability.temporal_stability(images, frames, load_ground_truth(6, 0, Fraction(10), 64, 48), None) == {}
