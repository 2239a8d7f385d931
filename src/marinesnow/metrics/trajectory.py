"""Trajectory files: TUM ``t tx ty tz qx qy qz qw`` and SUBVO's ``gt1.csv`` (X, Z in cm).

A :class:`Trajectory` holds, per frame, its index in the recording, the camera position
and, where the file has them, camera-to-world rotations (OpenCV camera axes).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from ..errors import UserError


@dataclass(frozen=True)
class Trajectory:
    """``frames`` ``(N,)`` int frame indices; ``positions`` ``(N, 3)``; ``rotations`` ``(N, 3, 3)`` or None.

    ``unit`` names the length unit of the positions (``"m"``, ``"cm"``, or ``"sfm"`` for a
    monocular reconstruction's arbitrary scale).
    """

    frames: np.ndarray
    positions: np.ndarray
    rotations: np.ndarray | None
    unit: str

    def poses(self) -> np.ndarray:
        """``(N, 4, 4)`` camera-to-world matrices (needs rotations)."""
        if self.rotations is None:
            raise ValueError("this trajectory has positions only")
        p = np.tile(np.eye(4), (len(self.frames), 1, 1))
        p[:, :3, :3] = self.rotations
        p[:, :3, 3] = self.positions
        return p

    def select(self, frames) -> Trajectory:
        """The rows for ``frames`` (in that order); raises KeyError for a missing one."""
        where = {int(f): i for i, f in enumerate(self.frames)}
        idx = np.array([where[int(f)] for f in frames], dtype=np.int64)
        return Trajectory(self.frames[idx], self.positions[idx],
                          None if self.rotations is None else self.rotations[idx], self.unit)


def poses_to_tum_rows(stamps: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """``(N, 8)`` rows ``t tx ty tz qx qy qz qw`` of camera-to-world ``poses`` ``(N, 4, 4)``."""
    q = Rotation.from_matrix(poses[:, :3, :3]).as_quat()  # x, y, z, w (scalar last, as TUM)
    return np.column_stack([stamps, poses[:, :3, 3], q])


def write_tum(path: str | os.PathLike, stamps: np.ndarray, poses: np.ndarray) -> None:
    """Write camera-to-world ``poses`` at ``stamps`` (seconds) as a TUM file."""
    from ..outputs import atomic_output

    rows = poses_to_tum_rows(np.asarray(stamps, float), np.asarray(poses, float))
    with atomic_output(path) as tmp:
        np.savetxt(tmp, rows, fmt="%.9f", header="timestamp tx ty tz qx qy qz qw")


def _finite_rows(path: Path, rows: np.ndarray) -> None:
    bad = ~np.isfinite(rows).all(axis=1)
    if bad.any():
        raise UserError(path, f"row {int(np.argmax(bad)) + 1} of the data holds NaN or infinity")


def read_tum(path: str | os.PathLike, fps: float, unit: str = "m") -> Trajectory:
    """A TUM file; each stamp ``t`` is frame ``round(t * fps)`` of the recording."""
    path = Path(path)
    try:
        rows = np.loadtxt(path, comments="#", ndmin=2)
    except (OSError, ValueError) as err:
        raise UserError(path, f"is not a TUM trajectory (t tx ty tz qx qy qz qw): {err}") from None
    if rows.shape[1] != 8:
        raise UserError(path, f"has {rows.shape[1]} columns; a TUM trajectory has 8 (t tx ty tz qx qy qz qw)")
    _finite_rows(path, rows)
    norms = np.linalg.norm(rows[:, 4:8], axis=1)
    if (norms < 1e-9).any():
        raise UserError(path, f"row {int(np.argmax(norms < 1e-9)) + 1}: the quaternion qx qy qz qw is zero")
    frames = np.rint(rows[:, 0] * fps).astype(np.int64)
    rot = Rotation.from_quat(rows[:, 4:8]).as_matrix()
    return Trajectory(frames, rows[:, 1:4].copy(), rot, unit)


def read_subvo(path: str | os.PathLike) -> Trajectory:
    """SUBVO ``gt1.csv``: one row per frame, ``X Position (cm),Z Position (cm)``.

    The crawler moves in the X–Z plane, so the positions are ``(X, 0, Z)`` in cm; row ``i``
    is frame ``i`` of the image folder (frames in name order). No orientations.
    """
    path = Path(path)
    try:
        rows = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except (OSError, ValueError) as err:
        raise UserError(path, f"is not a SUBVO ground truth (X,Z in cm per row): {err}") from None
    if rows.shape[1] != 2:
        raise UserError(path, f"has {rows.shape[1]} columns; SUBVO's gt1.csv has 2 (X, Z in cm)")
    _finite_rows(path, rows)
    pos = np.column_stack([rows[:, 0], np.zeros(len(rows)), rows[:, 1]])
    return Trajectory(np.arange(len(rows)), pos, None, "cm")


def read_trajectory(path: str | os.PathLike, fps: float) -> Trajectory:
    """TUM (``.txt``/``.tum``) or SUBVO (``.csv``), chosen by the file's suffix."""
    path = Path(path)
    if not path.exists():
        raise UserError(path, "does not exist")
    if path.suffix.lower() == ".csv":
        return read_subvo(path)
    return read_tum(path, fps)
