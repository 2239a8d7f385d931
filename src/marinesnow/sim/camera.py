"""Pinhole camera, vehicle paths and TUM pose files.

Camera frame: OpenCV (x right, y down, z forward). A pose is camera-to-world: ``R`` (3, 3)
with the camera axes as columns in world coordinates, and the camera centre ``c`` (3,).
Pixel ``(u, v)`` (column, row; integer at pixel centres) sees the ray
``R @ ((u - cx) / fx, (v - cy) / fy, 1)`` from ``c``; a ray parameter ``t`` along that
unnormalised direction *is* the z-depth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .randomise import camera_altitude


@dataclass(frozen=True)
class Intrinsics:
    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @classmethod
    def from_fov(cls, width: int, height: int, hfov_deg: float) -> Intrinsics:
        f = (width / 2.0) / np.tan(np.deg2rad(hfov_deg) / 2.0)
        return cls(float(f), float(f), (width - 1) / 2.0, (height - 1) / 2.0, int(width), int(height))

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    def to_json(self) -> dict:
        return {"model": "pinhole", "fx": self.fx, "fy": self.fy, "cx": self.cx, "cy": self.cy,
                "width": self.width, "height": self.height, "distortion": [0.0, 0.0, 0.0, 0.0, 0.0],
                "convention": "OpenCV camera frame (x right, y down, z forward); pixel centres at "
                              "integer coordinates; depth.npz holds z-depth in metres"}

    def rays(self, step: int = 1, offset: int = 0) -> np.ndarray:
        """Camera-frame ray directions with unit z: ``(H', W', 3)`` float32 (every ``step`` pixels)."""
        u = np.arange(offset, self.width, step, dtype=np.float64)
        v = np.arange(offset, self.height, step, dtype=np.float64)
        uu, vv = np.meshgrid((u - self.cx) / self.fx, (v - self.cy) / self.fy)
        return np.stack([uu, vv, np.ones_like(uu)], -1).astype(np.float32)


# ---------------------------------------------------------------------------- rotations


def rotation_from_attitude(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """Camera-to-world rotation of a camera heading ``yaw`` (radians from +x, counter-clockwise
    seen from above), tilted down by ``pitch`` and rolled by ``roll`` about its optical axis."""
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    z = np.array([cp * cy, cp * sy, -sp])          # forward
    x = np.array([sy, -cy, 0.0])                   # right (horizontal)
    y = np.cross(z, x)                             # down-ish
    R = np.stack([x, y, z], 1)
    cr, sr = np.cos(roll), np.sin(roll)
    Rroll = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1.0]])
    return R @ Rroll


def quaternion_from_matrix(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(qx, qy, qz, qw)`` of a rotation matrix, with ``qw >= 0``."""
    m = np.asarray(R, np.float64)
    tr = np.trace(m)
    if tr > 0:
        s = np.sqrt(tr + 1.0) * 2
        q = np.array([(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s])
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = np.array([0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s])
    elif m[1, 1] > m[2, 2]:
        s = np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = np.array([(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s])
    else:
        s = np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = np.array([(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s])
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def matrix_from_quaternion(q) -> np.ndarray:
    x, y, z, w = np.asarray(q, np.float64) / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def small_rotation(rx: float, ry: float, rz: float) -> np.ndarray:
    """Rotation by the vector ``(rx, ry, rz)`` (radians, Rodrigues)."""
    import cv2

    R, _ = cv2.Rodrigues(np.array([rx, ry, rz], np.float64))
    return R


# ---------------------------------------------------------------------------- paths


class _Wander:
    """A smooth, seeded wobble: a sum of three sinusoids with unit peak amplitude."""

    PERIODS = (23.0, 11.0, 6.5)

    def __init__(self, rng: np.random.Generator):
        self.phase = rng.uniform(0, 2 * np.pi, 3)
        self.scale = rng.uniform(0.8, 1.25, 3)

    def __call__(self, t):
        t = np.asarray(t, np.float64)
        w = (np.sin(2 * np.pi * t * self.scale[0] / self.PERIODS[0] + self.phase[0])
             + 0.6 * np.sin(2 * np.pi * t * self.scale[1] / self.PERIODS[1] + self.phase[1])
             + 0.3 * np.sin(2 * np.pi * t * self.scale[2] / self.PERIODS[2] + self.phase[2]))
        return w / 1.9

    def integral(self, t):
        """Antiderivative of ``__call__`` (zero at t = 0)."""
        t = np.asarray(t, np.float64)
        out = np.zeros_like(t)
        for amp, per, k in ((1.0, self.PERIODS[0], 0), (0.6, self.PERIODS[1], 1), (0.3, self.PERIODS[2], 2)):
            om = 2 * np.pi * self.scale[k] / per
            out += amp * (np.cos(self.phase[k]) - np.cos(om * t + self.phase[k])) / om
        return out / 1.9


class Path:
    """Camera pose as a function of time (seconds); see :meth:`pose`."""

    def __init__(self, spec: dict, scene, fx: float):
        self.fx = float(fx)
        self.kind = spec["path"]
        self.cam = spec["camera"]
        self.scene = scene
        rng = np.random.default_rng(np.random.SeedSequence([int(spec["path_seed"]), 7]))
        self.w = {k: _Wander(rng) for k in ("speed", "yaw", "pitch", "roll", "heave", "sway")}
        self.jitter = rng.standard_normal((4096, 3))
        self.start_x = float(spec["start_x_m"])
        self.altitude = camera_altitude(spec)  # camera.altitude_m, or a seeded draw (randomise)

    def pose(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(R, c)``: camera-to-world rotation (3, 3) and centre (3,) at time ``t``."""
        c = self.cam
        if self.kind == "hover":
            x = self.start_x
            y = float(self.scene.pipe_y(x)) + c["lateral_m"]
            centre = np.array([x, y, self.altitude])
            R = rotation_from_attitude(np.deg2rad(c["heading_deg"]), np.deg2rad(c["pitch_deg"]), 0.0)
            jit = float(c["jitter_px"])
            if jit > 0:
                # Sub-pixel attitude jitter: a smooth random walk, rotation only.
                k = t * 2.0
                i = int(np.floor(k))
                f = k - i
                j = (1 - f) * self.jitter[i % 4096] + f * self.jitter[(i + 1) % 4096]
                R = R @ small_rotation(*(j * jit / self.fx / np.sqrt(3)))
            return R, centre
        wa = c["wander"]
        v = c["speed_mps"]
        x = self.start_x + v * t + v * wa["speed_frac"] * float(self.w["speed"].integral(t))
        y = float(self.scene.pipe_y(x)) + c["lateral_m"] + wa["sway_m"] * float(self.w["sway"](t))
        z = self.altitude + wa["heave_m"] * float(self.w["heave"](t))
        yaw = float(self.scene.pipe_heading(x)) + np.deg2rad(c["heading_deg"] + wa["yaw_deg"] * float(self.w["yaw"](t)))
        pitch = np.deg2rad(c["pitch_deg"] + wa["pitch_deg"] * float(self.w["pitch"](t)))
        roll = np.deg2rad(wa["roll_deg"] * float(self.w["roll"](t)))
        return rotation_from_attitude(yaw, pitch, roll), np.array([x, y, z])


def tum_lines(times, poses) -> str:
    """TUM trajectory text: one ``t tx ty tz qx qy qz qw`` line per pose (camera-to-world)."""
    out = ["# timestamp tx ty tz qx qy qz qw  (camera-to-world; world z up, metres)"]
    for t, (R, c) in zip(times, poses):
        q = quaternion_from_matrix(R)
        out.append(f"{t:.6f} {c[0]:.9f} {c[1]:.9f} {c[2]:.9f} {q[0]:.9f} {q[1]:.9f} {q[2]:.9f} {q[3]:.9f}")
    return "\n".join(out) + "\n"


def read_tum(path) -> tuple[np.ndarray, list[tuple[np.ndarray, np.ndarray]]]:
    """Times and ``(R, c)`` poses of a TUM trajectory file."""
    rows = np.loadtxt(path, comments="#", ndmin=2)
    return rows[:, 0], [(matrix_from_quaternion(r[4:8]), r[1:4]) for r in rows]
