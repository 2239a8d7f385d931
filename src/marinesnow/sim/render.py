"""Rendering one recording frame by frame: background, marine snow, camera.

:class:`Recording` holds everything that is fixed for a recording (scene tile, path, optics,
particles); :meth:`Recording.frames` yields a :class:`FrameOut` per frame, in order (the
particles move from frame to frame). The snowy frame and its clean twin share everything
but the snow layer, including the sensor noise's random field, so they differ only where
particles are.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..sim import raycast
from .camera import Intrinsics, Path
from .exposure import exposure_hunting, flicker_series, metered_exposure, wb_drift_series
from .gusts import gust_series
from .noise import NoiseBank, gaussian_field
from .scene import GROWTH, STEEL, Scene, _smoothstep
from .shutter import apply_rolling_shutter, rolling_shutter_maps, row_times
from .snow import Particles
from .snowlayer import snow_layer, visible_particles
from .water import Water, tone

DETAIL_OCTAVES = ((0.05, 1.0), (0.018, 0.8), (0.007, 0.6), (0.003, 0.45))  # (feature m, weight)
STRIP_PIXELS = 40000  # pixels per strip of rows in the shading
SPECKS_M = (0.018, 0.007)  # octaves whose extremes are shell hash (bright) and pebbles (dark)


@dataclass
class FrameOut:
    index: int
    time: float
    pose: tuple            # (R (3, 3), c (3,)) camera-to-world
    clean: np.ndarray      # (H, W, 3) uint8
    snowy: np.ndarray      # (H, W, 3) uint8
    depth: np.ndarray      # (H, W) float32 z-depth, 0 where open water
    alpha: np.ndarray      # (H, W) float32 snow occlusion (0..1)
    particles: np.ndarray  # (m, 6) float32 visible particles: u, v, z, radius_px, diameter_mm, contrast
    in_view: int           # particles drawn (any contrast)
    exposure: float = 1.0  # the frame's exposure gain (auto-exposure, metering, hunting, flicker)


class Recording:
    """Everything fixed for one resolved spec (see ``presets.resolve_spec``)."""

    def __init__(self, spec: dict):
        self.spec = spec
        W, H = int(spec["width"]), int(spec["height"])
        self.intr = Intrinsics.from_fov(W, H, spec["camera"]["hfov_deg"])
        self.scene = Scene(spec["scene"])
        self.path = Path(spec, self.scene, self.intr.fx)
        self.fps = float(spec["fps"])
        self.n_frames = int(round(spec["duration_s"] * self.fps))
        self.times = np.arange(self.n_frames) / self.fps
        self.poses = [self.path.pose(t) for t in self.times]
        self.max_range = float(spec["max_range_m"])
        self.tile = self._tile()
        self.water = Water(spec, self.intr, self.max_range)
        rays = self.intr.rays()
        self.ru, self.rv = np.ascontiguousarray(rays[..., 0]), np.ascontiguousarray(rays[..., 1])
        self.ray_norm = np.linalg.norm(rays, axis=-1).astype(np.float32)
        self.inv_ray_norm = (1 / self.ray_norm).astype(np.float32)
        self.vignette = self.water.vignette()
        self.gain = self._auto_gain() * float(spec["sensor"]["exposure"])
        self.gain0 = self.gain  # before the per-frame metering (sensor.metering)
        self.wb = np.asarray(spec["sensor"]["white_balance"], np.float32)
        # The vignetting and the white balance as full (H, W, 3) arrays: numpy multiplies
        # those many times faster than it broadcasts a length-1 or length-3 last axis.
        self.vignette3 = np.ascontiguousarray(np.broadcast_to(self.vignette, (H, W, 3)))
        self.wb3 = np.ascontiguousarray(np.broadcast_to(self.wb, (H, W, 3)))
        self.wb0, self.wb3_0 = self.wb, self.wb3
        s = spec["sensor"]
        self.flicker = flicker_series(s, self.fps, self.n_frames) * exposure_hunting(s, self.fps, self.n_frames)
        self.wb_drift = wb_drift_series(s, self.fps, self.n_frames)
        self.gust = gust_series(spec["snow"]["gusts"], int(spec["snow"]["gusts"]["seed"]), self.n_frames, 1.0 / self.fps)
        self.optics = dict(spec["optics"])
        self.optics["psf_px"] = spec["optics"]["psf_mrad"] * 1e-3 * self.intr.fx
        self.detail = NoiseBank(int(spec["scene"]["seed"]) + 7919)
        self._bg_cache = None

    # ------------------------------------------------------------------ setup
    def _tile(self):
        """Bake the part of the scene the camera can see: the bounding box of every view
        frustum (cut at ``max_range_m``; a convex pyramid, bounded by its apex and far
        corners), plus a margin for the exposure-time motion and the grid's edge."""
        W, H = self.intr.width, self.intr.height
        corners = np.array([[(u - self.intr.cx) / self.intr.fx, (v - self.intr.cy) / self.intr.fy, 1.0]
                            for u in (0, W - 1) for v in (0, H - 1)]) * self.max_range
        pts = []
        for R, c in self.poses[:: max(1, int(self.fps // 2))] + [self.poses[-1]]:
            pts.append(c[None])
            pts.append(c[None] + corners @ R.T)
        pts = np.concatenate(pts)
        lo = pts[:, :2].min(0) - 1.0
        hi = pts[:, :2].max(0) + 1.0
        return self.scene.tile(lo[0], hi[0], lo[1], hi[1])

    def _auto_gain(self) -> float:
        """Exposure that puts a grey (albedo 0.35) wall facing the camera at 2 m on the axis
        at 0.45 scene-linear in green: so lamp power and water change brightness physically,
        not the exposure."""
        P = np.array([[0.0, 0.0, 2.0]], np.float32)
        n = np.array([[0.0, 0.0, -1.0]], np.float32)
        E = self.water.irradiance(P, n)[0]
        L = 0.35 * E / np.pi * np.exp(-self.water.c * 2.0)
        return float(0.45 / L[1])

    def _haze(self, depth: np.ndarray, k: int):
        """The snow's haze in frame ``k`` (H, W, 3), or None: the lamps' cone in the fine
        material that comes with the particles, so it follows the density (and its gusts).
        It is part of the water in both frames: the clean twin is the scene without the
        particles one could remove, not without the turbidity they come with."""
        sn = self.spec["snow"]
        beta = float(sn["haze_m2"]) * float(sn["density_per_m3"]) * float(self.gust[k])
        if beta <= 0:
            return None
        return self.water.haze(depth, beta)

    def _meter(self, L_bg: np.ndarray) -> None:
        """Set the exposure of the frame from its scene (``sensor.metering`` > 0; the same in
        both frames: the camera meters the scene, and the clean twin must share its exposure)."""
        s = self.spec["sensor"]
        if float(s["metering"]) > 0:
            self.gain = self.gain0 * metered_exposure(L_bg, self.vignette, self.gain0, float(s["metering"]),
                                                      float(s["metering_target"]))

    def _white_balance(self, k: int) -> None:
        """Set the white balance of frame ``k`` (``wb`` and its full-frame ``wb3``)."""
        d = self.wb_drift[k]
        self.wb = self.wb0 * d
        self.wb3 = np.empty_like(self.wb3_0)
        for ch in range(3):  # planes: a broadcast length-3 axis is many times slower
            self.wb3[..., ch] = self.wb3_0[..., ch] * d[ch]

    # ------------------------------------------------------------------ background
    def background(self, R: np.ndarray, c: np.ndarray):
        """Scene radiance (H, W, 3) float32 (water included) and z-depth (H, W) (0: open water)."""
        key = (R.tobytes(), c.tobytes())
        if self._bg_cache is not None and self._bg_cache[0] == key:
            return self._bg_cache[1]
        Rf = R.astype(np.float32)
        H, W = self.intr.height, self.intr.width
        ru, rv = self.ru, self.rv
        # World directions of the camera rays (unit camera-z), as planes.
        d = tuple(Rf[i, 0] * ru + Rf[i, 1] * rv + Rf[i, 2] for i in range(3))
        t_hf = raycast.heightfield_depth(c, d, self.tile, self.max_range, self.intr.fx)
        t_cy, which, axial = raycast.cylinder_hits(c, d, self.tile.cylinders, self.max_range, R, self.intr.K)
        cyl = t_cy < t_hf
        t = np.where(cyl, t_cy, t_hf)
        hit = np.isfinite(t)
        depth = np.where(hit, t, 0).astype(np.float32)
        L = np.empty((H, W, 3), np.float32)
        veil = self.water.backscatter(depth)  # lamp light scattered by the water, and daylight
        # Shade in strips of rows: a strip's temporaries stay in the CPU cache (several times
        # faster than whole-frame arrays for this long chain of elementwise steps).
        step = max(1, STRIP_PIXELS // W)
        for r0 in range(0, H, step):
            rows = slice(r0, min(r0 + step, H))
            L[rows] = self._shade(rows, Rf, c, tuple(p[rows] for p in d), depth[rows], hit[rows], cyl[rows],
                                  which[rows], axial[rows])
            L[rows] += veil[rows]
        out = (L, depth)
        self._bg_cache = (key, out)
        return out

    def _shade(self, rows, Rf, c, d, depth, hit, cyl, which, axial):
        """Surface radiance at the camera (rows of the frame): textures, normals, lamps."""
        ru, rv = self.ru[rows], self.rv[rows]
        px = np.float32(c[0]) + depth * d[0]
        py = np.float32(c[1]) + depth * d[1]

        gx, gy = self.tile.grid_coords(px, py)
        surf = raycast._remap(self.tile.surface, gx, gy)
        geom = raycast._remap(self.tile.geom, gx, gy)
        speck = raycast._remap(self.tile.speck, gx, gy)
        albedo, amp, nrm = surf[..., :3], surf[..., 3], geom[..., :3]
        tex_u, tex_v = px, py + geom[..., 3]
        if cyl.any():
            pz = np.float32(c[2]) + depth * d[2]
            tex_u, tex_v = tex_u.copy(), tex_v.copy()
            self._cylinders((px, py, pz), cyl, which, axial, surf, geom, speck, tex_u, tex_v)
        nx, ny, nz = nrm[..., 0], nrm[..., 1], nrm[..., 2]
        inv = 1 / np.sqrt(np.maximum(nx * nx + ny * ny + nz * nz, np.float32(1e-12)))
        nx, ny, nz = nx * inv, ny * inv, nz * inv

        # Fine detail, band-limited to what a pixel can show (no shimmering at range).
        rng_m = depth * self.ray_norm[rows]
        cos_i = -(nx * d[0] + ny * d[1] + nz * d[2]) * self.inv_ray_norm[rows]
        cos_i = np.clip(cos_i, 0.2, 1.0)
        inv_foot = np.float32(self.intr.fx) * cos_i / np.maximum(rng_m, np.float32(1e-3))  # px per metre
        # Octaves fade in from 1.5 to 3.5 pixels per feature; shell hash and pebbles are the
        # bright and dark extremes of the two finer octaves. All of it scales the albedo
        # through two planes: albedo * gain + white.
        foot_max = float(inv_foot.max()) if inv_foot.size else 0.0
        D = np.zeros_like(depth)
        gain = None
        white = None
        norm = np.float32(1 / np.sqrt(sum(w * w for _, w in DETAIL_OCTAVES)))
        for oc, (size, wgt) in enumerate(DETAIL_OCTAVES):
            if foot_max * size / 2.0 - 0.75 <= 0:
                continue  # finer than any pixel here can show
            fade = np.clip(inv_foot * np.float32(size / 2.0) - np.float32(0.75), 0, 1)
            # Where an octave is faded out it adds nothing (D + 0, gain * 1, white + 0): a fine
            # octave that only the near pixels show is sampled at those pixels alone.
            live = np.flatnonzero(fade.reshape(-1) > 0)
            if live.size == 0:
                continue
            if live.size > 0.6 * fade.size:
                live = slice(None)
            fl = fade.reshape(-1)[live]
            ns = self.detail.sample(tex_u.reshape(-1)[live], tex_v.reshape(-1)[live], size, 40 + oc)
            D.reshape(-1)[live] += (np.float32(wgt) * norm * fl) * ns
            if size in SPECKS_M:
                w = fl * speck.reshape(-1)[live]
                bright = np.clip(ns * np.float32(1.25) - np.float32(2.0), 0, 1) * w
                dark = np.clip(ns * np.float32(-1.25) - np.float32(2.2), 0, 1) * w
                g = np.float32(1) - np.float32(0.6) * dark - bright
                if gain is None:
                    gain, white = np.ones_like(depth), np.zeros_like(depth)
                gain.reshape(-1)[live] *= g
                white.reshape(-1)[live] += bright
        gain = np.exp(amp * D) if gain is None else gain * np.exp(amp * D)
        white = None if white is None else np.float32(0.85) * white

        # Lighting in the camera frame (the lamps ride on the vehicle), one colour channel at
        # a time: numpy broadcasts a length-3 last axis against planes 20-70x slower than it
        # multiplies planes.
        Pc = (depth * ru, depth * rv, depth)
        nc = tuple(Rf[0, i] * nx + Rf[1, i] * ny + Rf[2, i] * nz for i in range(3))
        lamps = [(f, dk + rng_m) for f, dk in self.water.lamp_terms(Pc, nc)]
        neg_c = -self.water.c
        tint = self.water.colour / np.float32(np.pi)
        L = np.empty(depth.shape + (3,), np.float32)
        for ch in range(3):
            att = None
            for f, path in lamps:
                term = f * np.exp(neg_c[ch] * path)
                att = term if att is None else att + term
            a = albedo[..., ch] * gain
            if white is not None:
                a += white
            L[..., ch] = a * att * tint[ch]
        L[~hit] = 0
        return L

    def _cylinder_table(self):
        """Per-cylinder float32 columns (axis point, direction, frame vectors: (n,) arrays of
        x, y, z each), radius, kind; cached. The pixels' points are float32 world
        coordinates, so float32 loses nothing here."""
        if getattr(self, "_cyl_tab", None) is None:
            cyls = self.tile.cylinders
            a = np.array([c.a for c in cyls], np.float64).reshape(-1, 3)
            u = np.array([c.u for c in cyls], np.float64).reshape(-1, 3)
            e1 = np.array([np.cross(c.u, [0.0, 0.0, 1.0] if abs(c.u[2]) < 0.9 else [1.0, 0.0, 0.0]) for c in cyls])
            e1 = e1.reshape(-1, 3) / np.maximum(np.linalg.norm(e1.reshape(-1, 3), axis=1, keepdims=True), 1e-12)
            e2 = np.cross(u, e1)
            cols = tuple(tuple(np.ascontiguousarray(v[:, i], np.float32) for i in range(3)) for v in (a, u, e1, e2))
            r = np.array([c.radius for c in cyls], np.float32)
            pipe = np.array([c.kind == "pipe" for c in cyls], bool)
            self._cyl_tab = cols + (r, pipe)
        return self._cyl_tab

    def _pipe_tex(self):
        if getattr(self, "_pipe_cache", None) is None:
            x0 = self.tile.x0
            x1 = x0 + self.tile.height.shape[1] * self.tile.res
            self._pipe_cache = self.scene.pipe_texture(x0 - 1.0, x1 + 1.0)
        return self._pipe_cache

    def _cylinders(self, P, cyl, which, axial, surf, geom, speck, tex_u, tex_v):
        """Normals and per-pixel materials of the pixels that see a cylinder (in place; all
        cylinders of a kind textured in one pass)."""
        n = self.scene.noise
        a, u, e1, e2, r, pipe = self._cylinder_table()
        idx = np.flatnonzero(cyl)
        w = which.ravel()[idx].astype(np.intp)
        p = [P[i].ravel()[idx] for i in range(3)]
        ax = axial.ravel()[idx]
        # Unit normals: the point minus its foot on the axis (component planes, float32).
        radial = [p[i] - a[i][w] - ax * u[i][w] for i in range(3)]
        inv = 1 / np.sqrt(np.maximum(radial[0] * radial[0] + radial[1] * radial[1] + radial[2] * radial[2],
                                     np.float32(1e-24)))
        nn = [c * inv for c in radial]
        arc = np.arctan2(nn[0] * e2[0][w] + nn[1] * e2[1][w] + nn[2] * e2[2][w],
                         nn[0] * e1[0][w] + nn[1] * e1[1][w] + nn[2] * e1[2][w]) * r[w]
        col = np.empty((len(idx), 3), np.float32)
        tu = np.empty(len(idx), np.float32)
        tv = np.empty(len(idx), np.float32)
        am = np.empty(len(idx), np.float32)
        is_pipe = pipe[w]
        k = np.flatnonzero(is_pipe)
        if k.size:
            # The pipeline's coating, baked once per recording in (along, arc) coordinates.
            tex, tx0, tarc0, tres = self._pipe_tex()
            along = p[0][k]
            gx = (along - np.float32(tx0)) * np.float32(1 / tres)
            gy = (arc[k] - np.float32(tarc0)) * np.float32(1 / tres)
            t = raycast._remap(tex, gx, gy)
            col[k] = t[:, :3]
            tu[k], tv[k], am[k] = along, arc[k], t[:, 3]
        k = np.flatnonzero(~is_pipe)
        if k.size:
            # Marine growth on steel: white anemones, orange soft coral, brown mussel patches.
            uu = arc[k] + w[k].astype(np.float32) * 17.0
            vv = ax[k]
            base = STEEL * (1 + 0.2 * n.fbm(uu, vv, 0.4, 2, first_octave=60))[:, None]
            g1 = _smoothstep(0.2, 0.6, n.fbm(uu, vv, 0.25, 3, first_octave=62))[:, None]
            g2 = _smoothstep(0.5, 0.9, n.fbm(uu, vv, 0.15, 2, first_octave=65))[:, None]
            g3 = _smoothstep(0.3, 0.8, n.fbm(uu, vv, 0.6, 2, first_octave=67))[:, None]
            c = base * (1 - g3) + GROWTH[4] * g3
            c = c * (1 - g1) + GROWTH[1] * g1
            col[k] = c * (1 - g2) + GROWTH[0] * g2
            tu[k], tv[k], am[k] = uu, vv, 0.4
        sf = surf.reshape(-1, 4)   # views: remap's outputs are contiguous
        sf[idx, :3] = col
        sf[idx, 3] = am
        g = geom.reshape(-1, 4)
        for i in range(3):
            g[idx, i] = nn[i]
        speck.reshape(-1)[idx] = np.where(is_pipe, np.float32(0.1), np.float32(0.0))
        tex_u.reshape(-1)[idx] = tu
        tex_v.reshape(-1)[idx] = tv

    # ------------------------------------------------------------------ camera
    def develop(self, L: np.ndarray, k: int, noise_field: np.ndarray, vignette=None, wb=None) -> np.ndarray:
        """Scene radiance (..., 3) -> uint8 display (vignetting, exposure, flicker, white
        balance, tone curve, sensor noise from the given standard-normal field (..., 3)).
        ``vignette`` and ``wb``: those pixels' rows of ``vignette3`` and ``wb3`` (default:
        the whole frame)."""
        s = self.spec["sensor"]
        v = self.vignette3 if vignette is None else vignette
        w = self.wb3 if wb is None else wb
        x = L * (v * np.float32(self.gain * self.flicker[k])) * w
        y = tone(x, float(s["white"]))
        sigma = np.sqrt(np.float32(s["noise_shot"]) * y + np.float32(s["noise_read"] ** 2))
        y = y + sigma * noise_field
        return np.clip(y * np.float32(255.0) + np.float32(0.5), 0, 255).astype(np.uint8)

    def frames(self, start: int = 0, stop: int | None = None):
        """Yield :class:`FrameOut` for frames ``start..stop-1`` (the particles are simulated
        from frame 0 regardless, so any range gives the same frames as a full run)."""
        stop = self.n_frames if stop is None else min(stop, self.n_frames)
        particles = Particles(self.spec["snow"], self.poses[0][1], self.poses[0][0][:, 2])
        dt = 1.0 / self.fps
        H, W = self.intr.height, self.intr.width
        thr = float(self.spec["snow"]["visible_threshold"])
        white = float(self.spec["sensor"]["white"])
        for k in range(stop):
            if k < start:
                particles.advance(dt)
                continue
            R, c = self.poses[k]
            self._white_balance(k)
            L_bg, depth = self.background(R, c)
            haze = self._haze(depth, k)
            if haze is not None:  # in both frames: the water the particles float in
                L_bg = L_bg + haze
            readout = float(self.spec["sensor"]["readout_s"])
            if readout > 0:  # rolling shutter: each row from its own pose (the scene, in both frames)
                rows = [self.path.pose(float(self.times[k]) + dt_row) for dt_row in row_times(H, readout)]
                maps = rolling_shutter_maps(depth, self.intr.K, (R, c), rows, far=self.max_range * 100)
                L_bg, depth = apply_rolling_shutter(maps, L_bg, depth, nearest=(1,))
            self._meter(L_bg)
            S, A, tab = snow_layer(self, k, particles, depth, L_bg)
            rng = np.random.default_rng(np.random.SeedSequence([int(self.spec["sensor"]["seed"]), 0xA015E, k]))
            z = gaussian_field(rng, (H, W, 3))
            clean = np.empty((H, W, 3), np.uint8)
            step = max(1, STRIP_PIXELS // W)
            for r0 in range(0, H, step):
                rows = slice(r0, min(r0 + step, H))
                clean[rows] = self.develop(L_bg[rows], k, z[rows], self.vignette3[rows], self.wb3[rows])
            # Composite only where the snow layer is (elsewhere the snowy frame is the clean one,
            # bit for bit, by construction).
            alpha = 1 - np.exp(-A)
            m = A > 0
            snowy = clean.copy()
            if m.any():
                at = np.flatnonzero(m)
                a = alpha.reshape(-1)[at]
                keep, mix = np.repeat(1 - a, 3), np.repeat(a / A.reshape(-1)[at], 3)  # per channel
                L_snow = L_bg.reshape(-1, 3)[at] * keep.reshape(-1, 3) + S.reshape(-1, 3)[at] * mix.reshape(-1, 3)
                snowy.reshape(-1, 3)[at] = self.develop(L_snow, k, z.reshape(-1, 3)[at], self.vignette3.reshape(-1, 3)[at],
                                                        self.wb3.reshape(-1, 3)[at])
            parts = visible_particles(self, tab, L_bg, depth, k, white, thr)
            yield FrameOut(k, float(self.times[k]), (R, c), clean, snowy, depth, alpha.astype(np.float32),
                           parts, int(len(tab["z"])), float(self.gain * self.flicker[k]))
            particles.advance(dt)
