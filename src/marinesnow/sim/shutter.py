"""Rolling shutter: the rows of a frame exposed one after another.

A CMOS camera reads its rows out over ``sensor.readout_s``; row ``v`` is exposed at
``t + (v - (H - 1) / 2) * readout / H`` (the middle row at the frame's time, the time of its
pose in poses.txt). While the camera moves, each row sees the scene from its own pose: a
vertical edge tilts by the image speed times the readout. The background is rendered at the
frame's pose and resampled per row by the reprojection through its depth (first order in the
motion during the readout, exact for a pure rotation). The particles are drawn at the frame's
time (their streaks already show their motion), so they are not skewed.
"""

from __future__ import annotations

import cv2
import numpy as np


def row_times(height: int, readout: float) -> np.ndarray:
    """Time offset (H,) seconds of each row's exposure from the frame's time."""
    return (np.arange(height) - (height - 1) / 2.0) * (readout / height)


def rolling_shutter_maps(depth: np.ndarray, K: np.ndarray, pose: tuple, row_poses: list,
                         far: float = 1e3) -> tuple[np.ndarray, np.ndarray]:
    """``cv2.remap`` maps (H, W) float32 that turn a frame rendered at ``pose`` = (R (3, 3),
    c (3,)) camera-to-world into its rolling-shutter version, row ``v`` seen from
    ``row_poses[v]``. ``depth`` (H, W) z-depth in metres, 0 for open water (taken as ``far``).

    The rolling-shutter pixel (u, v) shows the scene point that the frame's pose sees at
    (u, v) moved by its reprojection into row v's pose: it samples the frame at
    (u, v) minus that displacement.
    """
    H, W = depth.shape
    R0, c0 = (np.asarray(x, np.float64) for x in pose)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    z = np.where(depth > 0, depth, far).astype(np.float64)
    ray = np.stack([(u - cx) / fx * z, (v - cy) / fy * z, z], -1)      # camera frame (H, W, 3)
    P = ray @ R0.T + c0                                                # world
    Rv = np.stack([np.asarray(r, np.float64) for r, _ in row_poses])  # (H, 3, 3)
    cv = np.stack([np.asarray(c, np.float64) for _, c in row_poses])  # (H, 3)
    q = np.einsum("hwi,hij->hwj", P - cv[:, None, :], Rv)            # R_v^T (P - c_v), per row
    zq = np.maximum(q[..., 2], 1e-6)
    pu = fx * q[..., 0] / zq + cx
    pv = fy * q[..., 1] / zq + cy
    return (2 * u - pu).astype(np.float32), (2 * v - pv).astype(np.float32)


def apply_rolling_shutter(maps: tuple, *images: np.ndarray, nearest: tuple = ()) -> list:
    """Each image (H, W[, C]) resampled by the maps (bilinear; those whose position is in
    ``nearest``: nearest, e.g. depth), edges replicated."""
    mx, my = maps
    out = []
    for i, img in enumerate(images):
        interp = cv2.INTER_NEAREST if i in nearest else cv2.INTER_LINEAR
        out.append(cv2.remap(img, mx, my, interp, borderMode=cv2.BORDER_REPLICATE))
    return out
