"""Temporal stability on rendered footage: how much a method's output flickers or jitters on the
static scene from one frame to the next, measured with the renderer's true geometry.

Each frame ``a`` that has a true depth map is warped onto the next frame ``b``: a pixel ``p`` of
``a`` at depth ``z`` is back-projected (``K``), moved through the true camera-to-world poses of
``a`` and ``b``, projected into ``b``, and ``b`` is sampled there (bilinear). The *warping error*
is the mean absolute difference (grey levels, over the three channels) between ``a(p)`` and the
warped ``b``, over the pixels that are valid in both frames: a finite positive depth, projected
inside ``b`` with a one-pixel margin, off the snow in ``a`` at ``p`` and in ``b`` at the
projection, and not occluded in ``b`` where ``b``'s depth is known.

Sub-pixel jitter or flicker of restored texture — what a 1-px epipolar threshold rejects as an
outlier — raises this error. A method must not be less stable than its own input (``none``).
Lower is not simply better: smoothing lowers it too (a median filter; the H.264 delivery, which
removes the sensor noise that the lossless clean twin keeps: on the demo's light sequence the
clean twin has 2.79 grey levels, its H.264 snowy input 1.48), so it is read against the input.
"""

from __future__ import annotations

import numpy as np

MARGIN_PX = 1.0
OCCLUSION_REL = 0.02  # a projected depth this much beyond b's own depth there is occluded


def project_pairs(depth_a: np.ndarray, K: np.ndarray, pose_a: np.ndarray, pose_b: np.ndarray):
    """Where each pixel of ``a`` lands in ``b``: ``(u, v, z_b)`` float arrays of ``depth_a``'s
    shape (NaN where the depth is not positive and finite or the point is behind ``b``).

    ``K``: intrinsics of the images (the depth maps have the images' size); poses: 4×4
    camera-to-world (OpenCV camera frame)."""
    h, w = depth_a.shape
    ys, xs = np.mgrid[0:h, 0:w].astype(np.float64)
    z = depth_a.astype(np.float64)
    ok = np.isfinite(z) & (z > 0)
    z = np.where(ok, z, np.nan)
    Kinv = np.linalg.inv(K)
    rays = np.stack([xs, ys, np.ones_like(xs)], axis=-1) @ Kinv.T
    cam_a = rays * z[..., None]
    a_to_b = np.linalg.inv(pose_b) @ pose_a
    cam_b = cam_a @ a_to_b[:3, :3].T + a_to_b[:3, 3]
    zb = cam_b[..., 2]
    zb = np.where(zb > 1e-6, zb, np.nan)
    pix = cam_b @ K.T
    return pix[..., 0] / zb, pix[..., 1] / zb, zb


def warp_error(img_a: np.ndarray, img_b: np.ndarray, depth_a: np.ndarray, K: np.ndarray, pose_a: np.ndarray,
               pose_b: np.ndarray, snow_a: np.ndarray | None = None, snow_b: np.ndarray | None = None,
               depth_b: np.ndarray | None = None) -> tuple[float, int]:
    """``(mean |a − warp(b)| in grey levels, valid pixels)`` of two ``(H, W, 3)`` uint8 frames
    (see the module docstring); ``snow_*``: ``(H, W)`` bool regions left out."""
    import cv2  # noqa: PLC0415

    h, w = depth_a.shape
    if img_a.shape[:2] != (h, w) or img_b.shape[:2] != (h, w):
        raise ValueError(f"frames {img_a.shape[:2]} / {img_b.shape[:2]} and depth {(h, w)} differ in size")
    u, v, zb = project_pairs(depth_a, K, pose_a, pose_b)
    valid = np.isfinite(u) & np.isfinite(v) & (u >= MARGIN_PX) & (u <= w - 1 - MARGIN_PX) & \
        (v >= MARGIN_PX) & (v <= h - 1 - MARGIN_PX)
    if snow_a is not None:
        valid &= ~snow_a
    ui = np.clip(np.rint(np.nan_to_num(u)), 0, w - 1).astype(int)
    vi = np.clip(np.rint(np.nan_to_num(v)), 0, h - 1).astype(int)
    if snow_b is not None:
        valid &= ~snow_b[vi, ui]
    if depth_b is not None:
        known = np.isfinite(depth_b[vi, ui]) & (depth_b[vi, ui] > 0)
        valid &= ~known | (np.nan_to_num(zb) <= depth_b[vi, ui] * (1 + OCCLUSION_REL))
    n = int(valid.sum())
    if n == 0:
        return float("nan"), 0
    warped = cv2.remap(img_b.astype(np.float32), np.nan_to_num(u).astype(np.float32),
                       np.nan_to_num(v).astype(np.float32), cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    diff = np.abs(img_a.astype(np.float32) - warped)[valid]
    return float(diff.mean()), n


def _resized(depth: np.ndarray, h: int, w: int) -> np.ndarray:
    import cv2  # noqa: PLC0415

    return depth if depth.shape == (h, w) else cv2.resize(depth, (w, h), interpolation=cv2.INTER_NEAREST)


def temporal_stability(images: list[np.ndarray], frames: list[int], gt, regions: list[np.ndarray] | None) -> dict:
    """``{"warp_error": mean over pairs, "warp_pairs": n}`` of a sequence (``images`` at recording
    ``frames``) against its ground truth ``gt`` (:class:`~marinesnow.metrics.gtfiles.GroundTruth`
    with depths, ``K`` and a trajectory with rotations); ``{}`` when that is missing.
    ``regions``: the per-frame snow regions (left out of the static scene)."""
    if gt.depths is None or not len(gt.depths) or gt.K is None or gt.trajectory is None \
            or gt.trajectory.rotations is None:
        return {}
    index = {f: i for i, f in enumerate(frames)}
    have = set(int(f) for f in gt.trajectory.frames)
    depth_of = {int(f): d for f, d in zip(gt.depth_frames, gt.depths)}
    h, w = images[0].shape[:2]
    errs = []
    for fa, da in sorted(depth_of.items()):
        fb = fa + 1
        if fa not in index or fb not in index or fa not in have or fb not in have:
            continue
        pa, pb = gt.trajectory.select([fa, fb]).poses()
        ia, ib = index[fa], index[fb]
        db = depth_of.get(fb)
        err, n = warp_error(images[ia], images[ib], _resized(da, h, w), gt.K, pa, pb,
                            None if regions is None else regions[ia], None if regions is None else regions[ib],
                            None if db is None else _resized(db, h, w))
        if n:
            errs.append(err)
    if not errs:
        return {}
    return {"warp_error": float(np.mean(errs)), "warp_pairs": len(errs)}
