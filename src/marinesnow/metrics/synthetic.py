"""A tiny ray-cast scene with known geometry, for the metrics' tests and benchmark.

A textured seabed (the plane ``z = 0``, world z up) with a few textured boxes on it, seen
by a pinhole camera moving over it. Rendering returns the RGB image and the true z-depth,
so that every geometric metric can be checked against the truth. :func:`add_snow`
composites bright, blurred, drifting particles in front of the scene (a crude marine-snow
stand-in, enough to check that the metrics move the right way).

Poses are camera-to-world ``(4, 4)`` with OpenCV camera axes (x right, y down, z forward).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np

_TABLE = 256  # lattice period of the value noise, in cells


@dataclass
class Scene:
    """Seabed and boxes; ``boxes`` rows are ``(xmin, ymin, zmin, xmax, ymax, zmax)`` in metres."""

    seed: int = 0
    boxes: np.ndarray = field(default_factory=lambda: np.array([
        [0.2, 0.9, 0.0, 0.7, 1.4, 0.35],
        [1.3, 1.5, 0.0, 1.7, 2.2, 0.5],
        [2.2, 0.6, 0.0, 2.9, 1.0, 0.25],
    ]))
    cells: tuple = (0.3, 0.1, 0.04, 0.016, 0.007)  # value-noise octaves (cell size, m)
    weights: tuple = (0.3, 0.25, 0.2, 0.15, 0.1)

    def __post_init__(self):
        rng = np.random.default_rng(self.seed)
        # Three noise channels per octave, mixed into colour: enough structure for any detector.
        self._tables = rng.random((len(self.cells), _TABLE, _TABLE, 3)).astype(np.float32)


def _noise(table: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Smooth value noise of one lattice ``(T, T, 3)`` at cell coordinates ``u``, ``v`` -> ``(..., 3)``."""
    iu, iv = np.floor(u), np.floor(v)
    fu, fv = (u - iu).astype(np.float32)[..., None], (v - iv).astype(np.float32)[..., None]
    fu, fv = fu * fu * (3 - 2 * fu), fv * fv * (3 - 2 * fv)  # smoothstep: no lattice creases
    i0 = iu.astype(np.int64) % _TABLE
    j0 = iv.astype(np.int64) % _TABLE
    i1, j1 = (i0 + 1) % _TABLE, (j0 + 1) % _TABLE
    a = table[j0, i0] * (1 - fu) + table[j0, i1] * fu
    b = table[j1, i0] * (1 - fu) + table[j1, i1] * fu
    return a * (1 - fv) + b * fv


def _texture(scene: Scene, s: np.ndarray, t: np.ndarray, face: np.ndarray) -> np.ndarray:
    """RGB in [0, 1] at surface coordinates ``(s, t)``; ``face`` offsets the pattern per face."""
    acc = np.zeros(s.shape + (3,), np.float32)
    off = face * 37.0
    for k, (cell, wgt) in enumerate(zip(scene.cells, scene.weights)):
        acc += wgt * _noise(scene._tables[k], s / cell + off, t / cell - off)
    lum = acc.mean(-1, keepdims=True)
    # Greenish seabed, brownish boxes.
    tint = np.where((face > 0)[..., None], np.float32([0.9, 0.7, 0.5]), np.float32([0.55, 0.85, 0.75]))
    rgb = tint * (0.5 + 3.0 * (lum - 0.5)) * 0.75 + 0.4 * (acc - lum)
    return np.clip(rgb, 0, 1)


def look_at(eye, target, up=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Camera-to-world pose at ``eye`` looking at ``target`` (OpenCV axes)."""
    eye, target, up = (np.asarray(a, float) for a in (eye, target, up))
    z = target - eye
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([x, y, z])
    pose[:3, 3] = eye
    return pose


def camera_path(n: int, step: float = 0.04, height: float = 1.4, seed: int = 0) -> np.ndarray:
    """``(n, 4, 4)`` poses gliding along +x over the scene, looking down and ahead, with a slight wobble."""
    rng = np.random.default_rng(seed)
    poses = []
    for i in range(n):
        x = -0.2 + step * i
        eye = (x, -0.4 + 0.02 * np.sin(i / 5), height + 0.02 * np.cos(i / 7))
        target = (x + 0.35 + 0.01 * rng.standard_normal(), 1.3, 0.0)
        poses.append(look_at(eye, target))
    return np.stack(poses)


def intrinsics(width: int, height: int, hfov_deg: float = 70.0) -> np.ndarray:
    """Pinhole ``K`` (3, 3) for an image ``width`` × ``height`` with the given horizontal field of view."""
    f = 0.5 * width / np.tan(np.radians(hfov_deg) / 2)
    return np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])


def _cast(scene: Scene, origin: np.ndarray, dirs: np.ndarray):
    """Nearest hit along ``dirs`` ``(M, 3)`` (unnormalised): ``t``, surface coords s/t, face id."""
    m = dirs.shape[0]
    best = np.full(m, np.inf)
    s = np.zeros(m)
    tt = np.zeros(m)
    face = np.zeros(m)
    with np.errstate(divide="ignore", invalid="ignore"):
        tf = -origin[2] / dirs[:, 2]
    hit = (dirs[:, 2] < 0) & (tf > 0)
    best[hit] = tf[hit]
    p = origin + dirs * best[:, None]
    s[hit], tt[hit] = p[hit, 0], p[hit, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / dirs
    for b, box in enumerate(scene.boxes):
        t1 = (box[:3] - origin) * inv
        t2 = (box[3:] - origin) * inv
        tmin = np.minimum(t1, t2)
        tmax = np.maximum(t1, t2)
        tmin = np.nan_to_num(tmin, nan=-np.inf)
        tmax = np.nan_to_num(tmax, nan=np.inf)
        tnear = tmin.max(1)
        tfar = tmax.min(1)
        axis = tmin.argmax(1)
        h = (tnear <= tfar) & (tnear > 1e-6) & (tnear < best)
        if not h.any():
            continue
        best[h] = tnear[h]
        ph = origin + dirs[h] * tnear[h, None]
        ax = axis[h]
        # Surface coordinates: the two world axes in the face's plane.
        s_ax = np.where(ax == 0, 1, 0)
        t_ax = np.where(ax == 2, 1, 2)
        s[h] = ph[np.arange(len(ph)), s_ax]
        tt[h] = ph[np.arange(len(ph)), t_ax]
        face[h] = 1 + b * 3 + ax
    return best, s, tt, face


def render(scene: Scene, K: np.ndarray, pose: np.ndarray, width: int, height: int,
           supersample: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """Image ``(H, W, 3)`` uint8 RGB and z-depth ``(H, W)`` float32 (metres; inf = no hit).

    Colour is averaged over ``supersample²`` rays per pixel (anti-aliasing, so that
    sub-pixel geometry behaves as in a real camera); depth is that of the pixel centre.
    """
    ss = supersample
    offs = (np.arange(ss) + 0.5) / ss - 0.5
    u = (np.arange(width)[None, :, None, None] + offs[None, None, None, :])
    v = (np.arange(height)[:, None, None, None] + offs[None, None, :, None])
    u, v = np.broadcast_arrays(u, v)
    kinv = np.linalg.inv(K)
    pix = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], 1)
    rays_cam = pix @ kinv.T  # z = 1: t along these rays is the z-depth
    dirs = rays_cam @ pose[:3, :3].T
    t, s, tt, face = _cast(scene, pose[:3, 3], dirs)
    col = _texture(scene, s, tt, face)
    # Water: distant surfaces fade to the water colour (keeps it looking underwater).
    water = np.array([0.05, 0.25, 0.35], np.float32)
    fade = np.exp(-0.08 * np.where(np.isfinite(t), t, 1e3))[:, None].astype(np.float32)
    col = col * fade + water * (1 - fade)
    img = col.reshape(height, width, ss, ss, 3).mean((2, 3))
    pc = np.stack([np.arange(width)[None, :].repeat(height, 0).ravel(),
                   np.arange(height)[:, None].repeat(width, 1).ravel(), np.ones(width * height)], 1)
    dc = (pc @ kinv.T) @ pose[:3, :3].T
    depth, *_ = _cast(scene, pose[:3, 3], dc)
    return (np.clip(img, 0, 1) * 255 + 0.5).astype(np.uint8), depth.reshape(height, width).astype(np.float32)


def render_sequence(n: int, width: int, height: int, seed: int = 0, step: float = 0.04,
                    supersample: int = 2):
    """``n`` frames of the default scene: images ``(n, H, W, 3)``, depths ``(n, H, W)``, poses, K."""
    scene = Scene(seed=seed)
    K = intrinsics(width, height)
    poses = camera_path(n, step=step, seed=seed)
    imgs, deps = zip(*(render(scene, K, p, width, height, supersample) for p in poses))
    return np.stack(imgs), np.stack(deps), poses, K


def add_snow(images: np.ndarray, K: np.ndarray, density: float = 1.0, seed: int = 0) -> np.ndarray:
    """Composite drifting marine-snow particles onto ``images`` ``(N, H, W, 3)`` uint8.

    ``density`` scales the particle count (about 250 per frame at 1.0 for 640 pixels of
    width). Particles live in camera space between 0.3 and 1.5 m, drift and sink a little
    from frame to frame, and are drawn as blurred bright discs with radius ∝ 1/depth.
    """
    n, h, w = images.shape[:3]
    rng = np.random.default_rng(seed)
    count = int(250 * density * (w * h) / (640 * 360))
    z = rng.uniform(0.3, 1.5, count)
    x = (rng.uniform(0, w, count) - K[0, 2]) * z / K[0, 0]
    y = (rng.uniform(0, h, count) - K[1, 2]) * z / K[1, 1]
    size = rng.uniform(0.002, 0.008, count)  # particle radius, m
    bright = rng.uniform(0.5, 1.0, count)
    vel = rng.normal(0, 0.01, (count, 3)) + np.array([0.0, 0.012, 0.0])  # mostly sinking (y down)
    out = np.empty_like(images)
    for i in range(n):
        alpha = np.zeros((h, w), np.float32)
        px = x + vel[:, 0] * i
        py = y + vel[:, 1] * i
        pz = np.clip(z + vel[:, 2] * i, 0.2, None)
        u = K[0, 0] * px / pz + K[0, 2]
        v = K[1, 1] * py / pz + K[1, 2]
        r = K[0, 0] * size / pz
        vis = (u > -10) & (u < w + 10) & (v > -10) & (v < h + 10)
        for uu, vv, rr, bb in zip(u[vis], v[vis], r[vis], bright[vis]):
            cv2.circle(alpha, (int(round(uu * 4)), int(round(vv * 4))), max(1, int(round(rr * 4))),
                       float(bb), -1, lineType=cv2.LINE_AA, shift=2)
        alpha = np.clip(cv2.GaussianBlur(alpha, (0, 0), 0.8), 0, 1)[..., None]
        snow = np.array([235, 240, 230], np.float32)
        out[i] = np.clip(images[i] * (1 - alpha) + snow * alpha + 0.5, 0, 255).astype(np.uint8)
    return out


def write_recording(folder, n: int, width: int, height: int, fps: int = 10, seed: int = 0,
                    snow: float = 1.0, step: float = 0.04, depth_every: int = 5, supersample: int = 2) -> dict:
    """A recording folder laid out as the simulator's demo recordings.

    ``video.mkv`` (snowy), ``clean.mkv`` (its clean twin), ``poses.txt`` (TUM, camera-to-world,
    frame ``i`` at ``i / fps``), ``intrinsics.json``, ``depth.npz`` (``depth`` (F, H, W) metres,
    ``frames`` (F,), every ``depth_every``-th frame). Returns the paths.
    """
    import json
    from pathlib import Path

    from ..clips.video import write_video
    from ..outputs import atomic_output
    from .trajectory import write_tum

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    images, depths, poses, K = render_sequence(n, width, height, seed=seed, step=step, supersample=supersample)
    snowy = add_snow(images, K, density=snow, seed=seed + 1) if snow > 0 else images
    paths = {"video": folder / "video.mkv", "clean": folder / "clean.mkv", "poses": folder / "poses.txt",
             "intrinsics": folder / "intrinsics.json", "depth": folder / "depth.npz"}
    write_video(paths["video"], snowy, fps)
    write_video(paths["clean"], images, fps)
    write_tum(paths["poses"], np.arange(n) / fps, poses)
    paths["intrinsics"].write_text(json.dumps({"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2],
                                               "width": width, "height": height}))
    keep = np.arange(0, n, depth_every)
    with atomic_output(paths["depth"]) as tmp:
        with open(tmp, "wb") as fh:
            np.savez_compressed(fh, depth=depths[keep].astype(np.float32), frames=keep)
    return paths
