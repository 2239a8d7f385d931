"""The snow layer of a rendered frame: the particles in view, projected with their motion
during the exposure, lit by the lamps through the water, splatted; and which of them are visible
(the simulator's ground truth of the particles a detector should find)."""

from __future__ import annotations

import numpy as np

from .snow import Particles, footprint_radius, splat, to_camera
from .water import tone


def snow_layer(rec, k: int, particles: Particles, depth: np.ndarray, L_bg: np.ndarray):
    """Snow layer of frame ``k`` of the :class:`~marinesnow.sim.render.Recording` ``rec``:
    ``S`` (H, W, 3), summed alpha ``A`` (H, W), per-particle table (camera-frame position,
    radius, diameter, radiance, kernel peak) of those drawn."""
    t = rec.times[k]
    tau = float(rec.spec["exposure_s"])
    R, c = rec.poses[k]
    R0, c0 = rec.path.pose(t - tau / 2)
    R1, c1 = rec.path.pose(t + tau / 2)
    X = particles.wrapped(c, R[:, 2])
    x, y, z = to_camera(X, c, R)
    intr = rec.intr
    near = np.float32(rec.spec["snow"]["near_m"])
    # Generous frustum cull (big blurred discs reach in from outside the frame).
    lim_x = np.float32((intr.width / 2 + 300) / intr.fx)
    lim_y = np.float32((intr.height / 2 + 300) / intr.fy)
    keep = particles.present(rec.gust[k])  # this frame's gust: which particles are in the water
    keep &= (z > near) & (z < np.float32(rec.max_range)) & (np.abs(x) < lim_x * z) & (np.abs(y) < lim_y * z)
    idx = np.flatnonzero(keep)
    v = particles.velocity(idx) * (tau / 2)
    Xi = X[:, idx]
    P0 = np.stack(to_camera(Xi - v, c0, R0), 1)
    P1 = np.stack(to_camera(Xi + v, c1, R1), 1)
    Pm = np.stack([x[idx], y[idx], z[idx]], 1).astype(np.float64)
    z = Pm[:, 2]
    z0 = np.maximum(P0[:, 2], near)
    z1 = np.maximum(P1[:, 2], near)
    a = np.stack([intr.fx * P0[:, 0] / z0 + intr.cx, intr.fy * P0[:, 1] / z0 + intr.cy], 1)
    b = np.stack([intr.fx * P1[:, 0] / z1 + intr.cx, intr.fy * P1[:, 1] / z1 + intr.cy], 1)
    diam = particles.diam[idx]
    radius, r_g = footprint_radius(diam, z, intr.fx, rec.optics)
    # The outline: an ellipse of the particle's aspect (same area), blurred by the defocus and
    # the lens; ``radius`` stays the equivalent (geometric-mean) radius, ``minor`` and
    # ``stretch`` give the splat its shape. Blur rounds the outline and smooths its lumps.
    sh = particles.shape
    asp = sh["aspect"][idx]
    blur2 = np.maximum(radius ** 2 - r_g ** 2, 0)
    r_min = np.sqrt(r_g ** 2 / asp + blur2)
    r_maj = np.sqrt(r_g ** 2 * asp + blur2)
    radius = np.sqrt(r_min * r_maj)
    ext = radius + 2 + 0.5 * np.hypot(*(b - a).T)
    mid = 0.5 * (a + b)
    on = (mid[:, 0] + ext > 0) & (mid[:, 0] - ext < intr.width) & (mid[:, 1] + ext > 0) & (mid[:, 1] - ext < intr.height)
    sel = np.flatnonzero(on)
    a, b, radius, r_g, z, Pm, diam = a[sel], b[sel], radius[sel], r_g[sel], z[sel], Pm[sel], diam[sel]
    r_min, r_maj, pid = r_min[sel], r_maj[sel], idx[sel]
    E = rec.water.irradiance(Pm.astype(np.float32)).astype(np.float64)
    # (Per channel and with full-shape operands: numpy broadcasts short axes slowly.)
    alb, dist = particles.albedo[idx[sel]], np.linalg.norm(Pm, axis=1)
    rad = np.empty(E.shape)
    for ch in range(3):
        rad[:, ch] = alb * E[:, ch] / np.pi * np.exp(-np.float64(rec.water.c[ch]) * dist)
    area = np.pi * r_g ** 2 * sh["opacity"][pid]  # translucent flocs occlude (and scatter) less
    # Leave out particles that change no pixel by a quarter of a grey level (most of the
    # tiny, distant ones) and small ones behind the scene.
    W, H = intr.width, intr.height
    mid = mid[sel]
    cu = np.clip(np.round(mid[:, 0]).astype(int), 0, W - 1)
    cv = np.clip(np.round(mid[:, 1]).astype(int), 0, H - 1)
    peak_alpha = np.repeat(np.minimum(area / (np.pi * np.maximum(radius, 0.7) ** 2), 1.0)[:, None], 3, 1)
    g = np.tile(np.float32(rec.gain) * rec.wb, (len(sel), 1))
    bg = L_bg[cv, cu] * g
    fg = bg * (1 - peak_alpha) + rad * g * peak_alpha
    white = float(rec.spec["sensor"]["white"])
    delta = np.abs(tone(fg.astype(np.float32), white) - tone(bg.astype(np.float32), white)).max(1)
    dc = depth[cv, cu]
    hidden = (dc > 0) & (z > dc + 0.05) & (radius < 8)
    strong = (delta > 0.25 / 255) & ~hidden
    a, b, radius, r_g, z, Pm, diam, rad, area, r_min, r_maj, pid = (
        x[strong] for x in (a, b, radius, r_g, z, Pm, diam, rad, area, r_min, r_maj, pid))
    sel = sel[strong]
    ang = sh["angle"][pid]
    # Shapes only where they show: lumps where the outline is resolved (not blurred, not
    # sub-pixel), stretch where it changes the footprint by a tenth of a pixel.
    sharp = np.clip((r_g / radius) * (r_g - 0.7), 0, 1)[:, None]
    lumps = sh["lumps"][pid] * sharp
    lumps[np.abs(lumps).max(1) < 0.02] = 0
    stretch = r_maj / r_min
    stretch[(r_maj - r_min) < 0.1] = 1.0
    shape = np.concatenate([stretch[:, None], np.cos(ang)[:, None], np.sin(ang)[:, None], lumps], 1)
    S, A, kmax = splat(a, b, r_min, area, rad, z, depth, rim=float(rec.spec["snow"]["rim"]), shape=shape)
    table = {"mid": mid[strong], "z": z, "radius": radius, "diam": diam, "radiance": rad,
             "kmax": kmax, "area": area, "streak": np.hypot(*(b - a).T), "stretch": stretch}
    return S, A, table


def visible_particles(rec, tab, L_bg, depth, k, white, thr) -> np.ndarray:
    """Particles in front of the scene at their centre whose own peak brightening of the
    display frame reaches ``thr``."""
    if len(tab["z"]) == 0:
        return np.zeros((0, 6), np.float32)
    H, W = L_bg.shape[:2]
    u = np.clip(np.round(tab["mid"][:, 0]).astype(int), 0, W - 1)
    v = np.clip(np.round(tab["mid"][:, 1]).astype(int), 0, H - 1)
    g = rec.gain * rec.flicker[k] * rec.vignette[v, u, 0]
    bg = L_bg[v, u] * rec.wb * g[:, None]
    peak_alpha = np.minimum(tab["kmax"] * tab["area"], 1.0)[:, None]
    fg = bg * (1 - peak_alpha) + tab["radiance"] * rec.wb * g[:, None] * peak_alpha
    contrast = (tone(fg.astype(np.float32), white) - tone(bg.astype(np.float32), white)).mean(1)
    inside = (tab["mid"][:, 0] >= 0) & (tab["mid"][:, 0] < W) & (tab["mid"][:, 1] >= 0) & (tab["mid"][:, 1] < H)
    dc = depth[v, u]
    front = (dc == 0) | (tab["z"] < dc)
    vis = inside & front & (contrast >= thr)
    return np.stack([tab["mid"][vis, 0], tab["mid"][vis, 1], tab["z"][vis], tab["radius"][vis],
                     tab["diam"][vis] * 1e3, contrast[vis]], 1).astype(np.float32)
