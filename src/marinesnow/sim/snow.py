"""Marine snow: a 3-D particle population, its motion, and its image (splatting).

Particles live in world-aligned cubes that follow the camera (ahead of it) with periodic
wrap-around: a particle that leaves through one face re-enters through the opposite one. The
cubes are stratified by particle size (small particles in a small cube) and their faces lie
where particles of that size are too faint to see.

* sizes: a truncated power law ``n(d) ~ d^-slope`` on ``[size_min, size_max]`` (most tiny, a
  few large); albedo: log-normal;
* motion: near-neutral buoyancy: a slow uniform current, a small sinking speed and turbulent
  velocities (an Ornstein-Uhlenbeck process per particle: random-walk-like, correlated over
  ``turbulence_tau_s``), in all directions;
* image: each particle is a soft disc whose radius combines the particle's geometric image
  and the thin-lens circle of confusion ``aperture * fx * |1/z - 1/z_focus|``, swept along
  its image-plane motion during the exposure (motion blur). Its total radiance x area equals
  the particle's (lamp-lit) radiance times its projected area, so it is energy preserving;
  its alpha (occlusion of the background) integrates to the projected area.
"""

from __future__ import annotations

import numpy as np

from .gusts import density_cap, patch_values
from .noise import gaussian_field

# Stamp sizes (pixels, odd): each particle is drawn in the smallest that holds its footprint.
STAMPS = (5, 7, 11, 19, 35, 67, 131, 259, 515)


def sample_diameters(rng: np.random.Generator, n: int, dmin: float, dmax: float, slope: float) -> np.ndarray:
    """Diameters from the truncated power law ``p(d) ~ d^-slope`` on ``[dmin, dmax]`` (inverse CDF)."""
    u = rng.uniform(size=n)
    if abs(slope - 1.0) < 1e-9:
        return dmin * (dmax / dmin) ** u
    a, b = dmin ** (1 - slope), dmax ** (1 - slope)
    return (a + u * (b - a)) ** (1 / (1 - slope))


def power_law_cdf(d, dmin, dmax, slope):
    """CDF of :func:`sample_diameters`' distribution (for tests)."""
    d = np.clip(d, dmin, dmax)
    if abs(slope - 1.0) < 1e-9:
        return np.log(d / dmin) / np.log(dmax / dmin)
    a, b = dmin ** (1 - slope), dmax ** (1 - slope)
    return (d ** (1 - slope) - a) / (b - a)


def particle_shapes(sh: dict, seed: int, n: int) -> dict:
    """Per-particle shape and translucency (own random stream): ``aspect`` (n,) >= 1 (length
    over width of the outline; flocs log-normal, a fraction of fibres ``fibre_aspect``-long),
    ``angle`` (n,) its orientation in the image (rad), ``lumps`` (n, 4) the 2nd- and 3rd-harmonic
    coefficients (cos, sin) of an irregular outline, ``opacity`` (n,) in [opacity_min, 1]."""
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x54A9E]))
    aspect = np.exp(np.abs(rng.standard_normal(n)) * float(sh["aspect_sigma"]))
    fibre = rng.uniform(size=n) < float(sh["fibre_fraction"])
    aspect[fibre] = rng.uniform(min(3.0, float(sh["fibre_aspect"])), float(sh["fibre_aspect"]), int(fibre.sum()))
    angle = rng.uniform(0, np.pi, n)
    lumps = np.clip(rng.normal(0, 0.5 * float(sh["lumpiness"]), (n, 4)), -0.3, 0.3)
    lumps[fibre] *= 0.3  # fibres are straight-ish
    opacity = rng.uniform(float(sh["opacity_min"]), 1.0, n)
    return {"aspect": aspect, "angle": angle, "lumps": lumps, "opacity": opacity}


def to_camera(X, c, R) -> tuple:
    """World points ``X`` = (x, y, z) arrays -> camera-frame (x, y, z) float32 arrays, for the
    camera-to-world pose ``(R, c)``. Written out: a BLAS call for a 3x3 product costs more
    than it saves (and spins threads)."""
    dx, dy, dz = (X[i] - c[i] for i in range(3))
    return tuple((R[0, j] * dx + R[1, j] * dy + R[2, j] * dz).astype(np.float32) for j in range(3))


class Particles:
    """The particle population of one recording (world frame, metres, seconds).

    The population is stratified by size: particles with diameters up to ``class_edges_mm[k]``
    live in a cube of side ``box_m[k]`` (small ones are invisible beyond a few metres, so
    their cube is small and holds few of them; large ones get a large cube). Together the
    classes give the power-law size distribution at ``density_per_m3`` everywhere inside the
    smallest cube, and the right density of each size class wherever it can be seen.

    State as structure of arrays: ``pos`` (3, n) float64 (unwrapped world positions),
    ``vel`` (3, n) float32 (turbulent velocities).
    """

    def __init__(self, p: dict, centre: np.ndarray, forward: np.ndarray):
        self.p = p
        self.rng = np.random.default_rng(np.random.SeedSequence([int(p["seed"]), 0x5A0]))
        dmin, dmax, slope = p["size_min_mm"] * 1e-3, p["size_max_mm"] * 1e-3, p["size_slope"]
        edges = [dmin] + [e * 1e-3 for e in p["class_edges_mm"] if dmin < e * 1e-3 < dmax] + [dmax]
        boxes = list(p["box_m"])[: len(edges) - 1]
        boxes += [boxes[-1]] * (len(edges) - 1 - len(boxes))
        # Made denser than the mean by the gusts' cap; at each instant only those whose
        # presence threshold lies below the gust factor are in the water (see gusts.py).
        self.cap = density_cap(p["gusts"])
        pos, diam, size = [], [], []
        self._classes = []  # (first, end, cube side) of each size class: contiguous in the arrays
        first = 0
        for lo, hi, L in zip(edges[:-1], edges[1:], boxes):
            frac = power_law_cdf(hi, dmin, dmax, slope) - power_law_cdf(lo, dmin, dmax, slope)
            n = int(self.rng.poisson(p["density_per_m3"] * self.cap * frac * L ** 3))
            c = self.box_centre(centre, forward, L)
            pos.append(c[:, None] + self.rng.uniform(-L / 2, L / 2, (3, n)))
            diam.append(sample_diameters(self.rng, n, lo, hi, slope))
            size.append(np.full(n, L))
            self._classes.append((first, first + n, float(L)))
            first += n
        self.pos = np.concatenate(pos, 1)
        self.diam = np.concatenate(diam)
        self.box = np.concatenate(size)
        n = self.n = len(self.diam)
        self.albedo = np.minimum(p["albedo_median"] * np.exp(p["albedo_sigma"] * self.rng.standard_normal(n)), 1.0)
        self.sigma = np.float32(p["turbulence_mps"])
        self.tau = float(p["turbulence_tau_s"])
        self.vel = self.sigma * self.rng.standard_normal((3, n), dtype=np.float32)   # stationary OU start
        self.drift = np.asarray(p["current_mps"], np.float64) + np.array([0, 0, -p["sink_mps"]])
        # Own streams, so that steady snow (no gusts) keeps the particles' other draws.
        g_rng = np.random.default_rng(np.random.SeedSequence([int(p["seed"]), 0x6A5]))
        self.presence = (g_rng.uniform(size=n) * self.cap) / patch_values(p["gusts"], int(p["seed"]), self.pos)

        self.shape = particle_shapes(p["shape"], int(p["seed"]), n)

    def present(self, factor: float) -> np.ndarray:
        """Which particles are in the water (n,) bool when the gust factor is ``factor``."""
        return self.presence < factor

    @staticmethod
    def box_centre(centre, forward, L):
        """Each cube sits ahead of the camera, its back face a little behind the lens, so that
        its far faces (where particles wrap around) lie beyond the range they can be seen at."""
        return np.asarray(centre, np.float64) + np.asarray(forward, np.float64) * (0.5 * L - 0.8)

    def velocity(self, idx=None) -> np.ndarray:
        """Velocities (3, n) (or of the particles ``idx``): current, sinking and turbulence."""
        v = self.vel if idx is None else self.vel[:, idx]
        return self.drift[:, None] + v

    def advance(self, dt: float) -> None:
        """Move by ``dt`` seconds (exact OU update of the turbulent velocities)."""
        if self.n == 0:
            return
        a = np.float32(np.exp(-dt / self.tau))
        v_old = self.vel
        self.vel = a * v_old + (self.sigma * np.float32(np.sqrt(1 - a * a))) \
            * gaussian_field(self.rng, (3, self.n))
        mean_v = np.float32(0.5 * dt) * (v_old + self.vel)
        for i in range(3):
            self.pos[i] += self.drift[i] * dt + mean_v[i]

    def wrapped(self, centre: np.ndarray, forward: np.ndarray) -> np.ndarray:
        """Positions (3, n) folded into each particle's cube around the camera (the stored
        positions stay unwrapped)."""
        out = np.empty_like(self.pos)
        for first, end, L in self._classes:
            m = slice(first, end)
            c = self.box_centre(centre, forward, L)
            rel = self.pos[:, m] - (c - 0.5 * L)[:, None]
            rel -= np.floor(rel * (1.0 / L)) * L
            out[:, m] = rel + (c - 0.5 * L)[:, None]
        return out


def footprint_radius(diam, z, fx, optics):
    """Image radius (px) of a particle of diameter ``diam`` (m) at depth ``z`` (m): geometric
    image, circle of confusion and the lens's own blur combined in quadrature, and the
    geometric radius alone."""
    r_g = 0.5 * diam * fx / z
    coc = optics["aperture_m"] * fx * np.abs(1.0 / z - 1.0 / optics["focus_m"])
    r = np.sqrt(r_g ** 2 + (0.5 * coc) ** 2 + optics["psf_px"] ** 2)
    return r, r_g


def splat(a: np.ndarray, b: np.ndarray, radius: np.ndarray, area: np.ndarray, radiance: np.ndarray,
          z: np.ndarray, depth: np.ndarray, rim: float = 0.25, shape: np.ndarray | None = None):
    """Draw particles as soft discs swept from ``a`` to ``b`` (pixel coords, (n, 2) as (u, v)).

    ``shape`` (n, 7) float (optional): ``stretch, cos, sin, c2, s2, c3, s3``: the outline is an
    ellipse ``stretch`` times longer along the image direction ``(cos, sin)`` than across
    (``radius`` is then its minor semi-axis), its edge modulated by the 2nd and 3rd angular
    harmonics (coefficients ``c2, s2, c3, s3``; an irregular floc); swept along the motion.

    ``radius`` (n,) px; ``area`` (n,) projected area in px^2 (the integral of its alpha);
    ``radiance`` (n, 3) the particle's radiance; ``z`` (n,) its depth; ``depth`` (H, W) the
    scene's z-depth (0 = open water) for the occlusion test.

    Returns ``S`` (H, W, 3) (sum of radiance x alpha), ``A`` (H, W) (sum of alpha) and, per
    particle, the peak of its normalised kernel (``kmax`` (n,), 0 if off-screen).
    """
    H, W = depth.shape
    n = len(radius)
    kmax = np.zeros(n)
    if n == 0:
        return np.zeros((H, W, 3), np.float32), np.zeros((H, W), np.float32), kmax
    a = a.astype(np.float32)
    b = b.astype(np.float32)
    # A pixel integrates light over its area: combine the footprint with the pixel's own
    # extent, so that no particle falls between pixel centres, however small.
    radius = np.sqrt(radius.astype(np.float32) ** 2 + np.float32(0.25))
    seg = b - a
    length = np.hypot(seg[:, 0], seg[:, 1])
    soft = np.float32(0.6) + np.float32(0.45) * radius  # defocused discs have soft edges
    # The kernel is zero beyond radius + soft/2 from the motion segment; one pixel of margin
    # for the stamp's integer centre.
    if shape is not None:
        shape = np.asarray(shape, np.float32)
        reach = radius * shape[:, 0] * (1 + np.abs(shape[:, 3:]).sum(1))
    else:
        reach = radius
    extent = reach + 0.5 * soft + 0.5 * length + 1.0
    mid = 0.5 * (a + b)
    size = 2 * np.ceil(extent) + 1
    bucket = np.searchsorted(np.asarray(STAMPS), size)
    # Round, smooth outlines (most: small or blurred) skip the shape arithmetic: their own
    # buckets, after the shaped ones' (key = stamp + stamps * round).
    ns = len(STAMPS) + 1
    if shape is not None:
        plain = (shape[:, 0] <= 1.0) & ~np.any(shape[:, 3:] != 0, axis=1)
        bucket = bucket + ns * plain
    else:
        bucket = bucket + ns
    far = np.where(depth > 0, depth, np.inf).astype(np.float32).ravel()
    z = np.asarray(z, np.float32)
    area = np.asarray(area, np.float32)
    rimf = np.float32(rim)
    idx_all, w_all, a_all = [], [], []
    for key in np.unique(bucket):
        sel = np.flatnonzero(bucket == key)
        shaped, bi = key < ns, key % ns
        if bi >= len(STAMPS):
            continue  # larger than the largest stamp: fills the frame; not drawn
        s = STAMPS[bi]
        h = s // 2
        off = np.arange(-h, h + 1, dtype=np.int64)
        c0 = np.floor(mid[sel]).astype(np.int64)                # stamp centre pixel
        px = c0[:, 0, None, None] + off[None, None, :]
        py = c0[:, 1, None, None] + off[None, :, None]
        # Distance from each pixel centre to the particle's motion segment.
        qx = (px - a[sel, 0, None, None]).astype(np.float32)
        qy = (py - a[sel, 1, None, None]).astype(np.float32)
        sx, sy = seg[sel, 0, None, None], seg[sel, 1, None, None]
        if shaped:
            # Into the outline's frame, its long axis compressed to the short one: there the
            # ellipse is a disc and the motion still a segment (an affine map keeps both).
            st, ce, se = (shape[sel, i, None, None] for i in range(3))
            qx, qy = (qx * ce + qy * se) / st, qy * ce - qx * se
            sx, sy = (sx * ce + sy * se) / st, sy * ce - sx * se
        ll = np.maximum(sx * sx + sy * sy, np.float32(1e-12))
        tt = np.clip((qx * sx + qy * sy) / ll, 0.0, 1.0)
        dx, dy = qx - tt * sx, qy - tt * sy
        dist = np.sqrt(dx * dx + dy * dy)
        R = radius[sel, None, None]
        if shaped:
            # Irregular outline: cos/sin of 2 and 3 times the angle around the nearest point of
            # the motion segment, from the offset alone (no arctan).
            inv = 1 / np.maximum(dist, np.float32(1e-6))
            ux, uy = dx * inv, dy * inv
            c2, s2 = ux * ux - uy * uy, 2 * ux * uy
            c3, s3 = ux * c2 - uy * s2, uy * c2 + ux * s2
            lm = [shape[sel, i, None, None] for i in range(3, 7)]
            R = R * (1 + lm[0] * c2 + lm[1] * s2 + lm[2] * c3 + lm[3] * s3)
        k = np.clip((R - dist) / soft[sel, None, None] + np.float32(0.5), 0.0, 1.0)
        # Spherical aberration of a defocused lens: the disc's rim is a little brighter.
        if R.size and float(R.max()) > 2.0:
            big = np.clip((R - 2.0) / 4.0, 0.0, 1.0)
            q = np.clip(dist / R, 0, 1)
            q2 = q * q
            k = k * (1 + rimf * big * q2 * q2)
        k /= np.maximum(k.sum(axis=(1, 2), keepdims=True), np.float32(1e-12))
        kmax[sel] = k.max(axis=(1, 2))
        # Rows and columns clipped separately (small arrays), combined by broadcasting.
        inb = ((py >= 0) & (py < H)) & ((px >= 0) & (px < W))
        flat = np.clip(py, 0, H - 1) * W + np.clip(px, 0, W - 1)
        # Only the pixels the kernel reaches (most of a small stamp is zero; adding zeros
        # changes no sum), in front of the scene.
        vis = inb & (z[sel, None, None] < far[flat]) & (k > 0)
        ka = k * area[sel, None, None]
        at = np.flatnonzero(vis)
        owner = at // (s * s)
        kav = ka.reshape(-1)[at]
        idx_all.append(flat.reshape(-1)[at])
        a_all.append(kav)
        rad = radiance[sel].astype(np.float32).T
        w_all.append([rad[ch][owner] * kav for ch in range(3)])
    S = np.zeros((H * W, 3), np.float32)
    A = np.zeros(H * W, np.float32)
    if idx_all:
        # Sums in float64 (bincount's), stored as float32.
        idx = np.concatenate(idx_all)
        for ch in range(3):
            S[:, ch] = np.bincount(idx, np.concatenate([w[ch] for w in w_all]), minlength=H * W)
        A[:] = np.bincount(idx, np.concatenate(a_all), minlength=H * W)
    return S.reshape(H, W, 3), A.reshape(H, W), kmax
