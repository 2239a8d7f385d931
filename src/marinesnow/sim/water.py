"""Water and light: attenuation, vehicle lamps, backscatter, vignetting, exposure, sensor noise.

Radiometry is linear and per channel (RGB). Lamps are fixed to the vehicle, so everything is
computed in the camera frame (metres; OpenCV axes). A lamp of intensity ``I`` with the beam
profile ``f(angle)`` gives the irradiance ``I f / d^2 exp(-c d)`` at distance ``d``; a
Lambertian surface of albedo ``rho`` returns ``rho E cos / pi``, attenuated by ``exp(-c r)`` on
its way to the camera (range ``r``). ``c`` is the beam attenuation coefficient per metre, red
largest. Backscatter is the lamp light scattered by the water along each camera ray, integrated
numerically once per recording (it depends only on the camera-frame geometry) into a table
indexed by range.
"""

from __future__ import annotations

import cv2
import numpy as np

from .randomise import lamp_layout


class Water:
    """Per-recording optics. ``spec['water']``, ``spec['lamps']``, ``spec['sensor']`` hold the
    parameters (see ``presets.DEFAULTS``)."""

    def __init__(self, spec: dict, intr, max_range: float):
        w, lamps, sensor = spec["water"], spec["lamps"], spec["sensor"]
        self.c = np.asarray(w["attenuation_per_m"], np.float32)          # (3,)
        self.beta = np.asarray(w["backscatter_per_m"], np.float32)       # (3,)
        self.g = float(w["phase_g"])
        self.ambient = np.asarray(w["ambient"], np.float32)
        self.intr = intr
        self.max_range = float(max_range)
        layout = lamp_layout(spec)  # the configured pair, or a seeded random layout
        self.layout = layout
        self.pos, self.axis, self.powers = layout.pos, layout.axis, layout.power
        self.spot_deg = float(lamps["spot_deg"])
        self.beam_deg = float(lamps["beam_deg"])
        self.spot_frac = float(lamps["spot_fraction"])
        self.colour = np.asarray(lamps["colour"], np.float32)
        self.sensor = sensor
        self._bs_table = None
        self._haze_table = None

    # ------------------------------------------------------------------ lamps
    def beam(self, cos_angle: np.ndarray) -> np.ndarray:
        """Beam profile: a hot spot plus a wide, steep-edged flood (1 on the axis).

        Written in ``a^2 = 2 (1 - cos)`` (the squared angle to within 4 % at 40 degrees), which
        spares an arccos per pixel.
        """
        a2 = np.maximum(np.float32(2) * (np.float32(1) - cos_angle), np.float32(0))
        s2 = a2 * np.float32((180 / np.pi / self.spot_deg) ** 2)
        b2 = a2 * np.float32((180 / np.pi / self.beam_deg) ** 2)
        spot = np.exp(-s2)
        flood = np.exp(-(b2 * b2 * b2))
        return np.float32(self.spot_frac) * spot + np.float32(1 - self.spot_frac) * flood

    def lamp_terms(self, P, n=None):
        """Per lamp, the irradiance before water attenuation and the lamp distance:
        ``[(f_k, d_k)]`` for camera-frame points ``P`` = (x, y, z) planes, on a surface of unit
        normal ``n`` (planes; ``None``: a small sphere, no cosine factor)."""
        x, y, z = P
        out = []
        for k in range(len(self.pos)):
            lx, ly, lz = (np.float32(v) for v in self.pos[k])
            ax, ay, az = (np.float32(v) for v in self.axis[k])
            vx, vy, vz = lx - x, ly - y, lz - z
            d2 = np.maximum(vx * vx + vy * vy + vz * vz, np.float32(1e-4))
            inv = 1 / np.sqrt(d2)
            cos_beam = -(vx * ax + vy * ay + vz * az) * inv
            f = self.beam(cos_beam) * (np.float32(self.powers[k]) / d2)
            if n is not None:
                f = f * np.maximum((vx * n[0] + vy * n[1] + vz * n[2]) * inv, 0)
            out.append((f, d2 * inv))
        return out

    def irradiance(self, P, n=None) -> np.ndarray:
        """Lamp irradiance (..., 3) at camera-frame points ``P`` (three planes, or an (..., 3)
        array), on a surface of unit normal ``n`` (same forms; ``None``: no cosine factor)."""
        if not isinstance(P, tuple):
            P = (P[..., 0], P[..., 1], P[..., 2])
            if n is not None:
                n = (n[..., 0], n[..., 1], n[..., 2])
        # Channel by channel: broadcasting a (3,) axis against planes is many times slower.
        lamps = self.lamp_terms(P, n)
        E = np.empty(np.shape(lamps[0][0]) + (3,), np.float32)
        for ch in range(3):
            e = None
            for f, d in lamps:
                term = f * np.exp(-self.c[ch] * d)
                e = term if e is None else e + term
            E[..., ch] = e * self.colour[ch]
        return E

    # ------------------------------------------------------------------ backscatter
    def _phase(self, cos_theta):
        g = self.g
        return (1 - g * g) / (4 * np.pi * (1 + g * g - 2 * g * cos_theta) ** 1.5)

    def backscatter_table(self, factor: int = 8, samples: int = 56, beta=None, ambient=True):
        """Cumulative backscatter along camera rays, ``(K, h, w, 3)`` at ranges ``ranges`` (K,).

        Computed on a grid of every ``factor``-th pixel; radiance units as the surface term.
        ``beta`` (3,): the scattering coefficient (default: the water's, cached);
        ``ambient``: add the residual daylight.
        """
        if beta is None and self._bs_table is not None:
            return self._bs_table
        beta_v = self.beta if beta is None else np.asarray(beta, np.float64)
        d = self.intr.rays(factor, factor // 2).astype(np.float64)
        norm = np.linalg.norm(d, axis=-1, keepdims=True)
        dh = d / norm                                   # unit ray directions
        s = np.geomspace(0.02, self.max_range * 1.8, samples)  # Euclidean distance along the ray
        integrand = np.zeros((samples,) + d.shape[:2] + (3,))
        for i, si in enumerate(s):
            P = (dh * si).astype(np.float32)
            E = self.irradiance(P).astype(np.float64)
            # Scattering angle between the lamp light's direction and the way back to the camera.
            ph = np.zeros(d.shape[:2])
            for k in range(len(self.pos)):
                inc = P - self.pos[k]
                inc /= np.linalg.norm(inc, axis=-1, keepdims=True)
                ph += self._phase(np.einsum("...i,...i->...", inc, -dh)) / len(self.pos)
            integrand[i] = beta_v * E * ph[..., None] * np.exp(-self.c * si)
        cum = np.zeros_like(integrand)
        cum[1:] = np.cumsum(0.5 * (integrand[1:] + integrand[:-1]) * np.diff(s)[:, None, None, None], axis=0)
        if ambient:
            # Residual daylight: the veil of open water, saturating with range.
            cum += self.ambient * (1 - np.exp(-self.c * s[:, None, None, None]))
        # Light scattered between the camera and the first sample is negligible (lamps sit beside it).
        table = (s.astype(np.float32), cum.astype(np.float32), norm[..., 0].astype(np.float32), factor)
        if beta is None:
            self._bs_table = table
        return table

    def backscatter(self, depth: np.ndarray, table=None) -> np.ndarray:
        """Water veil radiance (H, W, 3) (lamp backscatter plus residual daylight) in front of
        a full-resolution z-depth map (0 = open water); ``table``: another
        :meth:`backscatter_table` (default the water's)."""
        s, cum, norm, f = self.backscatter_table() if table is None else table
        h, w = cum.shape[1:3]
        H, W = depth.shape
        dl = depth[f // 2::f, f // 2::f][:h, :w]
        if dl.shape != (h, w):
            dl = cv2.resize(depth, (w, h), interpolation=cv2.INTER_NEAREST)
        r = np.where(dl > 0, dl * norm[: dl.shape[0], : dl.shape[1]], s[-1])
        k = np.clip(np.searchsorted(s, r) - 1, 0, len(s) - 2)
        a = np.clip((r - s[k]) / (s[k + 1] - s[k]), 0.0, 1.0)[..., None]
        ii, jj = np.indices(dl.shape)
        lo = cum[k, ii, jj]
        hi = cum[k + 1, ii, jj]
        b = lo + a * (hi - lo)
        return cv2.resize(b, (W, H), interpolation=cv2.INTER_LINEAR)

    def haze(self, depth: np.ndarray, beta: float) -> np.ndarray:
        """The lamps' cone lit in the snow's fine, unresolved material (H, W, 3): the
        backscatter of a spectrally flat scattering coefficient ``beta`` (1/m) in front of
        ``depth`` (linear in ``beta``: one table at 1/m, scaled)."""
        if self._haze_table is None:
            self._haze_table = self.backscatter_table(beta=np.ones(3), ambient=False)
        return self.backscatter(depth, self._haze_table) * np.float32(beta)

    # ------------------------------------------------------------------ camera
    def vignette(self) -> np.ndarray:
        """Relative illumination falloff of lens and port (H, W, 1) float32."""
        intr = self.intr
        d = intr.rays()
        rr = np.hypot(d[..., 0], d[..., 1])
        corner = np.hypot(intr.cx / intr.fx, intr.cy / intr.fy)
        v = 1 - self.sensor["vignetting"] * (rr / corner) ** 2.5
        return v[..., None].astype(np.float32)


def tone(x: np.ndarray, white: float) -> np.ndarray:
    """Scene-linear (after exposure) -> display [0, 1]: a filmic shoulder, then sRGB."""
    y = x * (1 + x / (white * white)) / (1 + x)
    y = np.clip(y, 0.0, 1.0)
    return np.where(y <= 0.0031308, 12.92 * y, 1.055 * np.power(y, 1 / 2.4, dtype=np.float32) - 0.055)
