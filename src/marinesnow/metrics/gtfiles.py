"""The ground truth beside a recording: the clean twin, camera poses, intrinsics and depth maps,
read and checked against the video they belong to (one line naming the file on a mismatch)."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

from ..clips.video import read_frames
from ..errors import UserError
from ..metrics import groundtruth as gt_mod
from .trajectory import Trajectory, read_trajectory


@dataclass
class GroundTruth:
    """Ground truth of a sequence, already cut to its frames.

    ``clean``: frame -> RGB image of the clean twin. ``trajectory``: camera positions (and
    rotations) by recording frame index. ``K``: pinhole intrinsics for the video's size.
    ``depth_frames`` ``(F,)`` and ``depths`` ``(F, h, w)`` z-depth (their own size; ``K`` is
    rescaled to it).
    """

    clean: dict | None = None
    trajectory: Trajectory | None = None
    K: np.ndarray | None = None
    depth_frames: np.ndarray | None = None
    depths: np.ndarray | None = None


def read_intrinsics(path: str | os.PathLike, width: int, height: int) -> np.ndarray:
    """``K`` from ``intrinsics.json`` (fx, fy, cx, cy, width, height), rescaled to ``width`` × ``height``."""
    path = Path(path)
    try:
        d = json.loads(path.read_text())
        fx, fy, cx, cy = (float(d[k]) for k in ("fx", "fy", "cx", "cy"))
        w0, h0 = float(d.get("width", width)), float(d.get("height", height))
    except FileNotFoundError:
        raise UserError(path, "does not exist") from None
    except (ValueError, KeyError, TypeError) as err:
        raise UserError(path, f"is not an intrinsics file with fx, fy, cx, cy, width, height ({err})") from None
    for key, v in (("fx", fx), ("fy", fy), ("width", w0), ("height", h0)):
        if not (np.isfinite(v) and v > 0):
            raise UserError(path, f"key '{key}': {v:g} must be a positive number")
    if not (np.isfinite(cx) and np.isfinite(cy)):
        raise UserError(path, "keys 'cx', 'cy' must be finite numbers")
    sx, sy = width / w0, height / h0
    return np.array([[fx * sx, 0, (cx + 0.5) * sx - 0.5], [0, fy * sy, (cy + 0.5) * sy - 0.5], [0, 0, 1.0]])


def read_depths(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """``(frames (F,), depths (F, H, W) float32)`` from ``depth.npz``.

    Keys ``depth`` and ``frames`` (or ``depths``/``frame_indices``/``indices``); failing those,
    the one 3-D array and the one 1-D integer array.
    """
    path = Path(path)
    try:
        z = np.load(path)
    except (OSError, ValueError) as err:
        raise UserError(path, f"is not a readable .npz ({err})") from None
    with z:
        keys = list(z.keys())
        dk = next((k for k in ("depth", "depths") if k in keys), None) or \
            next((k for k in keys if z[k].ndim == 3), None)
        fk = next((k for k in ("frames", "frame_indices", "indices", "frame") if k in keys), None) or \
            next((k for k in keys if z[k].ndim == 1 and np.issubdtype(z[k].dtype, np.integer)), None)
        if dk is None or fk is None:
            raise UserError(path, f"needs a (F, H, W) depth array and an (F,) frame-index array (has {keys})")
        depths, frames = z[dk].astype(np.float32), z[fk].astype(np.int64)
    if len(frames) != len(depths):
        raise UserError(path, f"has {len(depths)} depth maps but {len(frames)} frame indices")
    return frames, depths


def load_ground_truth(n_frames: int, first_frame: int, fps: Fraction, width: int, height: int,
                      clean=None, poses=None, intrinsics=None, depth=None) -> GroundTruth:
    """Read the ground-truth files that exist, cut to recording frames ``first_frame`` … ``+ n_frames``."""
    g = GroundTruth()
    last = first_frame + n_frames
    if clean is not None:
        g.clean = {}
        start, end = Fraction(first_frame) / fps, Fraction(last) / fps
        for fr in read_frames(clean, start, end, fps):
            g.clean[fr.index] = fr.image
        if not g.clean:
            raise UserError(clean, f"has no frames in {first_frame}–{last - 1} (the sequence's range)")
        gt_mod.check_clean_twin(clean, g.clean, n_frames, first_frame, width, height)
    if poses is not None:
        g.trajectory = read_trajectory(poses, float(fps))
    if intrinsics is not None:
        g.K = read_intrinsics(intrinsics, width, height)
    if depth is not None:
        frames, depths = read_depths(depth)
        keep = (frames >= first_frame) & (frames < last)
        g.depth_frames, g.depths = frames[keep], depths[keep]
    return g


# --------------------------------------------------------------------------- evaluate
