"""The synthetic seabed: a pure function of (scene parameters, world point).

World frame: metres, ``z`` up, the mean seabed at ``z = 0``; a concrete-coated pipeline runs
along ``+x`` (meandering gently about ``y = 0``, resting partly buried in a shallow trench), a
cable lies beside it, and the vertical legs of a jacket (with a diagonal brace each) stand
beside the pipeline at regular intervals.

Geometry that is a heightfield (seabed relief, sand ripples, cobbles, boulders, sea life, the
cable) is baked into a :class:`Tile`: a regular grid over the part of the world that a
recording can see, holding height, normal and material (linear albedo plus the amplitude of
the fine procedural detail). The pipeline and the jacket members are analytic cylinders,
textured per pixel in their own (along, around) coordinates.

Everything random is keyed by the scene seed and by world cells (rocks, sea life), never by
the tile, so two recordings that view the same place see the same scene.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .noise import NoiseBank

# Linear albedo palettes (RGB). Chosen by eye against underwater survey footage.
SAND = np.array([0.50, 0.44, 0.33], np.float32)
MUD = np.array([0.27, 0.25, 0.20], np.float32)
ROCKS = np.array([[0.30, 0.29, 0.27], [0.32, 0.26, 0.19], [0.22, 0.22, 0.22], [0.38, 0.34, 0.28]], np.float32)
GROWTH = np.array([[0.80, 0.38, 0.10], [0.82, 0.80, 0.74], [0.70, 0.33, 0.45], [0.76, 0.66, 0.22],
                   [0.30, 0.26, 0.10]], np.float32)
CONCRETE = np.array([0.40, 0.40, 0.37], np.float32)
JOINT = np.array([0.17, 0.15, 0.13], np.float32)
ANODE = np.array([0.55, 0.55, 0.55], np.float32)
CABLE = np.array([0.05, 0.05, 0.045], np.float32)
STEEL = np.array([0.26, 0.20, 0.14], np.float32)
GRAVEL = np.array([0.30, 0.29, 0.26], np.float32)
ALGAE = np.array([[0.09, 0.15, 0.05], [0.20, 0.17, 0.06]], np.float32)  # green weed, brown kelp

# Material channels of a tile: albedo R, G, B, detail amplitude, speck weight, and the offset
# from world y to the texture's v coordinate (arc length round the pipe and the cable, so their
# steep flanks are not textured with stretched streaks).
N_MATERIAL = 6


@dataclass(frozen=True)
class Cylinder:
    """A finite cylinder: axis from ``a`` along the unit vector ``u`` for ``length`` metres."""

    a: np.ndarray
    u: np.ndarray
    length: float
    radius: float
    kind: str  # "pipe" | "leg" | "brace"


@dataclass
class Tile:
    """Baked heightfield geometry and material on a grid (row = y, column = x).

    ``height``: (ny, nx) float32 metres; ``surface``: (ny, nx, 4) float32 (linear albedo RGB,
    detail amplitude); ``geom``: (ny, nx, 4) float32 (unit world normal, texture v offset in
    metres); ``speck``: (ny, nx) float32 weight of bright shell specks. Four-channel grids
    because ``cv2.remap`` is fastest on them. Grid node ``(i, j)`` is the world point
    ``(x0 + j * res, y0 + i * res)``.
    """

    x0: float
    y0: float
    res: float
    height: np.ndarray
    surface: np.ndarray
    geom: np.ndarray
    speck: np.ndarray
    cylinders: list

    @property
    def normal(self) -> np.ndarray:
        return self.geom[..., :3]

    # Cached: the ray caster asks for them several times a frame (a full scan of the grid each).
    @cached_property
    def hmin(self) -> float:
        return float(self.height.min())

    @cached_property
    def hmax(self) -> float:
        return float(self.height.max())

    def grid_coords(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fractional grid column/row of world points (float32, for ``cv2.remap``)."""
        return (((x - self.x0) / self.res).astype(np.float32),
                ((y - self.y0) / self.res).astype(np.float32))


def _smoothstep(e0, e1, x):
    t = np.clip((x - e0) / (e1 - e0), 0.0, 1.0)
    return t * t * (3 - 2 * t)


class Scene:
    """The world for one scene seed; :meth:`tile` bakes the part a recording needs."""

    def __init__(self, params: dict):
        self.p = params
        self.seed = int(params["seed"])
        self.noise = NoiseBank(self.seed)
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, 1]))
        self.phase = rng.uniform(0, 2 * np.pi, 8)

    # ------------------------------------------------------------------ structure routes
    def pipe_y(self, x):
        pp = self.p["pipeline"]
        return pp["meander_m"] * np.sin(2 * np.pi * np.asarray(x) / pp["meander_period_m"] + self.phase[0])

    def pipe_heading(self, x):
        """Direction of the pipeline at ``x`` (radians from +x)."""
        pp = self.p["pipeline"]
        k = 2 * np.pi / pp["meander_period_m"]
        return np.arctan(pp["meander_m"] * k * np.cos(k * np.asarray(x) + self.phase[0]))

    def cable_y(self, x):
        c = self.p["cable"]
        x = np.asarray(x)
        return (self.pipe_y(x) + c["offset_m"] + 0.45 * np.sin(2 * np.pi * x / 23.0 + self.phase[1])
                + 0.15 * np.sin(2 * np.pi * x / 7.3 + self.phase[2]))

    def base_height(self, x, y):
        """Seabed relief without rocks, ripples or structures (metres)."""
        n = self.noise
        h = (0.16 * n.fbm(x, y, 9.0, 2, first_octave=0) + 0.05 * n.fbm(x, y, 2.2, 2, first_octave=2)
             + 0.012 * n.fbm(x, y, 0.45, 2, first_octave=4) + 0.003 * n.sample(x, y, 0.07, 6))
        # Scour trench under the pipeline and a low spoil berm beside it.
        dy = np.abs(y - self.pipe_y(x))
        h = h - 0.06 * np.exp(-(dy / 0.7) ** 2) + 0.035 * np.exp(-((dy - 1.3) / 0.5) ** 2)
        return h.astype(np.float32)

    # ------------------------------------------------------------------ jacket
    def pipe_axis_z(self, x):
        """Height of the pipeline's axis: resting in its trench, partly buried."""
        pp = self.p["pipeline"]
        x = np.asarray(x, np.float32)
        return self.base_height(x, self.pipe_y(x).astype(np.float32)) + pp["radius_m"] - pp["burial_m"]

    def pipe_texture(self, x0: float, x1: float, res: float = 0.01):
        """The pipeline's coating baked on a grid in (along = world x, arc round the pipe):
        ``(texture (n_arc, n_x, 4) float32 (albedo RGB, detail amplitude), x0, arc0, res)``.

        Concrete weight coat with growth patches, a dusting of sediment on its top, field
        joints and bracelet anodes at fixed spacing. Arc 0 is the pipe's side facing -y,
        -pi R its top (see the renderer's cylinder frame).
        """
        pp = self.p["pipeline"]
        r = pp["radius_m"]
        n = self.noise
        x0 = np.floor(x0 / res) * res
        xs = (x0 + np.arange(int(np.ceil((x1 - x0) / res)) + 1) * res).astype(np.float32)
        arc0 = -np.pi * r
        arcs = (arc0 + np.arange(int(np.ceil(2 * np.pi * r / res)) + 2) * res).astype(np.float32)
        U, V = np.meshgrid(xs, arcs)
        col = CONCRETE * (1 + 0.15 * n.fbm(U, V, 0.5, 3, first_octave=24))[..., None]
        growth = _smoothstep(0.2, 0.7, n.fbm(U, V, 0.35, 3, first_octave=20))[..., None]
        gcol = np.where((n.sample(U, V, 1.2, 23) > 0)[..., None], GROWTH[0], GROWTH[1])
        col = col * (1 - growth) + gcol * growth
        up = np.clip(-np.sin(V / r), 0, 1)  # the normal's upward part: sediment settles on top
        dust = (up ** 6 * 0.6 * _smoothstep(-0.3, 0.5, n.sample(U, V, 0.3, 21)))[..., None]
        col = col * (1 - dust) + SAND * dust
        sp = pp["joint_spacing_m"]
        joint = np.mod(U - sp * 0.3, sp) < 0.45
        anode = np.abs(np.mod(U, 4 * sp) - 2 * sp) < 0.25
        col = np.where(joint[..., None], JOINT, col)
        col = np.where(anode[..., None], ANODE, col)
        tex = np.concatenate([col, np.full(U.shape + (1,), 0.35, np.float32)], -1).astype(np.float32)
        return np.ascontiguousarray(tex), float(x0), float(arc0), float(res)

    def cylinders(self, x0: float, x1: float, y0: float, y1: float) -> list[Cylinder]:
        """The analytic members over a region: pipeline segments and jacket legs and braces."""
        out = []
        # The pipeline as a chain of straight 3 m segments following its meander and the
        # seabed (the chord of a 3 m segment departs from the curve by a few millimetres).
        seg = 3.0
        pr = self.p["pipeline"]["radius_m"]
        for k in range(int(np.floor(x0 / seg)) - 1, int(np.ceil(x1 / seg)) + 1):
            xa, xb = k * seg, (k + 1) * seg
            za, zb = (float(v) for v in self.pipe_axis_z(np.array([xa, xb])).ravel())
            a = np.array([xa, float(self.pipe_y(xa)), za])
            b = np.array([xb, float(self.pipe_y(xb)), zb])
            u = (b - a) / np.linalg.norm(b - a)
            # A hair of overlap so that no ray slips between two segments.
            out.append(Cylinder(a - 0.005 * u, u, float(np.linalg.norm(b - a)) + 0.01, pr, "pipe"))
        lp = self.p["legs"]
        first, spacing = lp["first_x_m"], lp["spacing_m"]
        k0 = int(np.floor((x0 - 12 - first) / spacing))
        k1 = int(np.ceil((x1 + 2 - first) / spacing))
        for k in range(k0, k1 + 1):
            rng = np.random.default_rng(np.random.SeedSequence([self.seed, 2, k + (1 << 20)]))
            x = first + k * spacing + rng.uniform(-1, 1)
            y = float(self.pipe_y(x)) + lp["offset_m"] + rng.uniform(-0.3, 0.3)
            if not (x0 - 12 <= x <= x1 + 2 and y0 - 2 <= y <= y1 + 2):
                continue
            out.append(Cylinder(np.array([x, y, -2.0]), np.array([0.0, 0.0, 1.0]), 30.0, lp["radius_m"], "leg"))
            # A brace leaves the leg low down and climbs along +x at about 40 degrees.
            ang = np.deg2rad(rng.uniform(35, 45))
            u = np.array([np.cos(ang), 0.0, np.sin(ang)])
            a = np.array([x, y, 0.7]) - u * lp["radius_m"] * 0.5
            out.append(Cylinder(a, u, 14.0, lp["brace_radius_m"], "brace"))
        return out

    # ------------------------------------------------------------------ tile
    def tile(self, x0: float, x1: float, y0: float, y1: float) -> Tile:
        """Bake the heightfield and materials over ``[x0, x1] x [y0, y1]`` (grid-aligned)."""
        res = float(self.p["grid_m"])
        x0 = np.floor(x0 / res) * res
        y0 = np.floor(y0 / res) * res
        nx = int(np.ceil((x1 - x0) / res)) + 1
        ny = int(np.ceil((y1 - y0) / res)) + 1
        xs = (x0 + np.arange(nx) * res).astype(np.float32)
        ys = (y0 + np.arange(ny) * res).astype(np.float32)
        X, Y = np.meshgrid(xs, ys)
        n = self.noise

        h = self.base_height(X, Y)
        # Sand ripples: an asymmetric wave whose crests wander and which fades in and out.
        rp = self.p["ripples"]
        theta = 0.5 + 0.2 * n.sample(X, Y, 8.0, 7)
        phase = (2 * np.pi / rp["wavelength_m"]) * (X * np.cos(theta) + Y * np.sin(theta)) \
            + 1.6 * n.sample(X, Y, 1.6, 8) + 0.5 * n.sample(X, Y, 0.45, 10)
        ramp = _smoothstep(-0.4, 0.6, n.fbm(X, Y, 3.0, 2, first_octave=9))
        h += 0.5 * rp["height_m"] * ramp * (np.sin(phase) + 0.3 * np.sin(2 * phase)).astype(np.float32)
        h += 0.002 * n.sample(X, Y, 0.02, 11)

        mat = np.zeros((ny, nx, N_MATERIAL), np.float32)
        colour_var = n.fbm(X, Y, 4.0, 2, first_octave=12)
        kind = self.p["seabed"]
        mud = 0.6 * _smoothstep(0.3, 1.1, n.fbm(X, Y, 2.5, 3, first_octave=14))[..., None]
        if kind == "mud":  # mostly silt, a few sandy patches
            mud = 0.75 + 0.25 * mud / 0.6
        base = GRAVEL if kind == "rock" else SAND
        sand = base * (1 + 0.12 * colour_var[..., None]) * (1 - 0.10 * ramp[..., None] * np.sin(phase)[..., None])
        mat[..., :3] = sand * (1 - mud) + MUD * mud
        mat[..., 3] = {"mud": 0.3, "rock": 0.6}.get(kind, 0.42)
        mat[..., 4] = 1.0 - 0.7 * mud[..., 0]
        if kind == "vegetation":
            # Weed beds: patches of low canopy, green or brown, rougher than the sand.
            veg = _smoothstep(0.05, 0.5, n.fbm(X, Y, 1.4, 3, first_octave=70))
            hue = _smoothstep(-0.3, 0.3, n.sample(X, Y, 5.0, 74))[..., None]
            col = ALGAE[0] * (1 - hue) + ALGAE[1] * hue
            col = col * (1 + 0.35 * n.fbm(X, Y, 0.08, 2, first_octave=75))[..., None]
            mat[..., :3] = mat[..., :3] * (1 - veg[..., None]) + col * veg[..., None]
            mat[..., 3] += 0.4 * veg
            mat[..., 4] *= 1 - veg
            h += (0.03 * veg * (1 + 0.5 * n.sample(X, Y, 0.05, 76))).astype(np.float32)

        t = _TileBuilder(self, x0, y0, res, X, Y, h, mat)
        t.cable()
        t.rocks()
        t.life()

        gy, gx = np.gradient(t.h.astype(np.float64), res)
        nrm = np.stack([-gx, -gy, np.ones_like(gx)], -1)
        nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
        geom = np.concatenate([nrm.astype(np.float32), t.mat[..., 5:6]], -1)
        return Tile(float(x0), float(y0), res, np.ascontiguousarray(t.h, np.float32),
                    np.ascontiguousarray(t.mat[..., :4]), np.ascontiguousarray(geom),
                    np.ascontiguousarray(t.mat[..., 4]),
                    self.cylinders(x0, x0 + nx * res, y0, y0 + ny * res))


class _TileBuilder:
    """Stamps structures, rocks and sea life into a tile's height and material grids."""

    def __init__(self, scene: Scene, x0, y0, res, X, Y, h, mat):
        self.s, self.x0, self.y0, self.res = scene, x0, y0, res
        self.X, self.Y, self.h, self.mat = X, Y, h, mat
        self.ny, self.nx = h.shape

    def _band(self, y_line, half: float):
        """Rows of the tile within ``half`` of a route ``y_line`` (per column): a slice."""
        ys = self.Y[:, 0]
        lo, hi = float(np.min(y_line)) - half, float(np.max(y_line)) + half
        i0 = int(np.searchsorted(ys, lo))
        i1 = int(np.searchsorted(ys, hi, side="right"))
        return slice(max(i0 - 1, 0), min(i1 + 1, self.ny))

    def cable(self):
        s, n = self.s, self.s.noise
        c = s.p["cable"]
        r = c["radius_m"]
        x_line = self.X[0]
        cy = s.cable_y(x_line).astype(np.float32)
        band = self._band(cy, r)
        if band.start >= band.stop:
            return
        X, Y, h, mat = self.X[band], self.Y[band], self.h[band], self.mat[band]
        dy = Y - cy[None, :]
        burial = (0.3 + 0.9 * _smoothstep(0.0, 0.8, n.sample(x_line, cy, 3.0, 26))) * r * 2
        axis_z = s.base_height(x_line, cy) + r - burial
        top = axis_z[None, :] + np.sqrt(np.maximum(r * r - dy * dy, 0.0))
        hit = (np.abs(dy) < r) & (top > h)
        h[...] = np.where(hit, top, h)
        dv = (r * np.arcsin(np.clip(dy / r, -1, 1)) - dy).astype(np.float32)
        mat[..., 5] = np.where(hit, dv, mat[..., 5])
        col = CABLE * (1 + 2.0 * _smoothstep(0.4, 1.0, n.sample(X, Y, 0.15, 27)))[..., None]
        mat[..., :3] = np.where(hit[..., None], col, mat[..., :3])
        mat[..., 3] = np.where(hit, 0.2, mat[..., 3])
        mat[..., 4] = np.where(hit, 0.0, mat[..., 4])

    def _cells(self, size: float, margin: float):
        x1 = self.x0 + self.nx * self.res
        y1 = self.y0 + self.ny * self.res
        for ix in range(int(np.floor((self.x0 - margin) / size)), int(np.floor((x1 + margin) / size)) + 1):
            for iy in range(int(np.floor((self.y0 - margin) / size)), int(np.floor((y1 + margin) / size)) + 1):
                yield ix, iy

    def _window(self, cx, cy, rad):
        j0 = max(int(np.floor((cx - rad - self.x0) / self.res)), 0)
        j1 = min(int(np.ceil((cx + rad - self.x0) / self.res)) + 1, self.nx)
        i0 = max(int(np.floor((cy - rad - self.y0) / self.res)), 0)
        i1 = min(int(np.ceil((cy + rad - self.y0) / self.res)) + 1, self.ny)
        if j0 >= j1 or i0 >= i1:
            return None
        return slice(i0, i1), slice(j0, j1)

    def rocks(self):
        s, n = self.s, self.s.noise
        rp = s.p["rocks"]
        pipe_r = s.p["pipeline"]["radius_m"]
        for kind, cell, density, rmed, rmin, rmax, hr in (
                (3, 5.0, rp["boulders_per_100m2"] / 100.0, 0.32, 0.18, 0.65, (0.45, 0.8)),
                (4, 2.0, rp["cobbles_per_m2"], 0.045, 0.02, 0.14, (0.4, 0.8))):
            for ix, iy in self._cells(cell, rmax * 1.6):
                rng = np.random.default_rng(np.random.SeedSequence([s.seed, kind, ix + (1 << 20), iy + (1 << 20)]))
                # Cobbles gather in fields: their density follows a slow noise (mean about 1).
                cx0, cy0 = np.float32((ix + 0.5) * cell), np.float32((iy + 0.5) * cell)
                patch = 1.0 if kind == 3 else 0.15 + 3.0 * float(_smoothstep(0.2, 1.2, n.sample(cx0, cy0, 7.0, 28)))
                count = rng.poisson(density * cell * cell * patch)
                for _ in range(count):
                    cx = (ix + rng.uniform()) * cell
                    cy = (iy + rng.uniform()) * cell
                    r = float(np.clip(rmed * np.exp(0.45 * rng.standard_normal()), rmin, rmax))
                    aspect = rng.uniform(0.75, 1.3)
                    ang = rng.uniform(0, np.pi)
                    hratio = rng.uniform(*hr)
                    col = ROCKS[rng.integers(len(ROCKS))] * rng.uniform(0.8, 1.2)
                    grow = rng.uniform() < (0.6 if kind == 3 else 0.25)
                    gcol = GROWTH[rng.integers(len(GROWTH))]
                    # Keep boulders off the pipeline (rocks do not rest on it).
                    if kind == 3 and abs(cy - float(s.pipe_y(cx))) < pipe_r + r:
                        continue
                    self._rock(cx, cy, r, aspect, ang, hratio, col, grow, gcol, kind)

    def _rock(self, cx, cy, r, aspect, ang, hratio, col, grow, gcol, kind):
        n = self.s.noise
        win = self._window(cx, cy, r * 1.5)
        if win is None:
            return
        X, Y = self.X[win], self.Y[win]
        dx, dy = X - cx, Y - cy
        u = (dx * np.cos(ang) + dy * np.sin(ang)) / (r * aspect)
        v = (-dx * np.sin(ang) + dy * np.cos(ang)) / (r / aspect)
        rho = np.sqrt(u * u + v * v)
        edge = 1 + 0.22 * n.sample(X, Y, r * 0.8, 30 + kind)
        q = rho / edge
        base = float(self.s.base_height(np.float32(cx), np.float32(cy)))
        prof = np.sqrt(np.maximum(1 - q * q, 0.0)) ** 1.3
        top = base - 0.25 * r * hratio + hratio * r * prof * (1 + 0.12 * n.sample(X, Y, r * 0.35, 32 + kind))
        hit = (q < 1) & (top > self.h[win])
        if not hit.any():
            return
        self.h[win] = np.where(hit, top, self.h[win])
        c = col * (1 + 0.25 * n.fbm(X, Y, r * 0.5, 2, first_octave=34))[..., None]
        if grow:
            g = _smoothstep(0.1, 0.6, n.fbm(X, Y, max(r * 0.3, 0.03), 2, first_octave=36) + 0.6 * prof - 0.3)
            c = c * (1 - g[..., None]) + gcol * g[..., None]
        m = self.mat[win]
        m[..., :3] = np.where(hit[..., None], c, m[..., :3])
        m[..., 3] = np.where(hit, 0.5, m[..., 3])
        m[..., 4] = np.where(hit, 0.3, m[..., 4])

    def life(self):
        """Sessile sea life and shell debris on the sand: small colourful flat blobs."""
        s, n = self.s, self.s.noise
        density = s.p["rocks"]["life_per_m2"]
        for ix, iy in self._cells(2.0, 0.1):
            rng = np.random.default_rng(np.random.SeedSequence([s.seed, 5, ix + (1 << 20), iy + (1 << 20)]))
            for _ in range(rng.poisson(density * 4.0)):
                cx = (ix + rng.uniform()) * 2.0
                cy = (iy + rng.uniform()) * 2.0
                r = rng.uniform(0.012, 0.045)
                col = GROWTH[rng.integers(len(GROWTH) - 1)] * rng.uniform(0.7, 1.1)
                win = self._window(cx, cy, r * 1.3)
                if win is None:
                    continue
                X, Y = self.X[win], self.Y[win]
                rho = np.hypot(X - cx, Y - cy) / (r * (1 + 0.3 * n.sample(X, Y, r, 40)))
                a = _smoothstep(1.0, 0.6, rho)[..., None]
                m = self.mat[win]
                m[..., :3] = m[..., :3] * (1 - a) + col * a
                self.h[win] = self.h[win] + 0.3 * r * a[..., 0]
