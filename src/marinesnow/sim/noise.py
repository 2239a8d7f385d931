"""Band-limited procedural noise sampled at world coordinates.

A :class:`NoiseBank` holds a few periodic tiles of smooth Gaussian noise (white noise
low-passed with a wrap-around Gaussian, unit variance). :meth:`NoiseBank.sample` evaluates one
tile at arbitrary world points with a given feature size: coordinates folded into one period,
then a bilinear ``cv2.remap`` (fast). Every octave of :meth:`NoiseBank.fbm` uses another tile, another
rotation and another offset, so the sum shows no period and no axis alignment.

Because the noise is a pure function of (seed, world point), every recording that renders the
same part of the scene sees the same texture, whatever part of the world its tile covers.
"""

from __future__ import annotations

import functools
from statistics import NormalDist

import cv2
import numpy as np

TILE = 1024          # tile side in texels (the period is TILE / TEXELS_PER_FEATURE features)
TEXELS_PER_FEATURE = 12.0  # feature size in tile texels (the low-pass sigma is a quarter of it)
N_TILES = 4


def _tile(rng: np.random.Generator) -> np.ndarray:
    white = rng.standard_normal((TILE, TILE)).astype(np.float32)
    # A wrap-around low-pass keeps the tile periodic (seamless under BORDER_WRAP).
    smooth = _wrap_blur(white, TEXELS_PER_FEATURE / 4.0)
    smooth -= smooth.mean()
    smooth /= smooth.std()
    return smooth


def _wrap_blur(img: np.ndarray, sigma: float) -> np.ndarray:
    """Periodic Gaussian blur (OpenCV's filters do not accept BORDER_WRAP): pad, blur, crop."""
    pad = int(np.ceil(4 * sigma))
    big = np.pad(img, pad, mode="wrap")
    big = cv2.GaussianBlur(big, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
    return np.ascontiguousarray(big[pad:-pad, pad:-pad])


class NoiseBank:
    """Seeded periodic noise tiles; ``sample``/``fbm`` evaluate them at world points.

    All outputs are ``float32`` with zero mean and (per octave) unit standard deviation.
    """

    def __init__(self, seed: int):
        rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x5EAF100D]))
        # One extra wrapped row and column: with coordinates folded into [0, TILE), bilinear
        # lookups then never leave the array (remap's fast path; BORDER_WRAP is 3x slower).
        self.tiles = [np.pad(_tile(rng), ((0, 1), (0, 1)), mode="wrap") for _ in range(N_TILES)]
        # A fixed table of per-octave rotations and offsets (radians, texels).
        self.angles = rng.uniform(0, 2 * np.pi, 64)
        self.offsets = rng.uniform(0, TILE, (64, 2))

    def sample(self, x: np.ndarray, y: np.ndarray, feature_m: float, octave: int = 0) -> np.ndarray:
        """Noise with features of about ``feature_m`` metres at world points ``(x, y)``.

        ``x``, ``y``: float arrays of one shape (metres), at most 2-D. Returns that shape.
        """
        a = self.angles[octave % 64]
        ox, oy = self.offsets[octave % 64]
        s = TEXELS_PER_FEATURE / feature_m
        c, sn = np.float32(np.cos(a) * s), np.float32(np.sin(a) * s)
        x = np.asarray(x, np.float32)
        y = np.asarray(y, np.float32)
        shape = x.shape
        x2, y2 = (x, y) if x.ndim == 2 else (x.reshape(1, -1), y.reshape(1, -1))
        # Rotate/scale into tile texels, folded into [0, TILE).
        u = c * x2 - sn * y2 + np.float32(ox)
        v = sn * x2 + c * y2 + np.float32(oy)
        u -= np.floor(u * np.float32(1 / TILE)) * np.float32(TILE)
        v -= np.floor(v * np.float32(1 / TILE)) * np.float32(TILE)
        out = _remap_wrap(self.tiles[octave % N_TILES], u, v)
        return out.reshape(shape)

    def fbm(self, x: np.ndarray, y: np.ndarray, feature_m: float, octaves: int, gain: float = 0.5,
            lacunarity: float = 2.0, first_octave: int = 0) -> np.ndarray:
        """Fractal sum of ``octaves`` noise octaves from ``feature_m`` down, normalised to unit std."""
        total = np.zeros(np.shape(x), np.float32)
        amp, norm, f = 1.0, 0.0, feature_m
        for i in range(octaves):
            total += np.float32(amp) * self.sample(x, y, f, first_octave + i)
            norm += amp * amp
            amp *= gain
            f /= lacunarity
        return total / np.float32(np.sqrt(norm))


def _remap_wrap(tile: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear lookup at folded coordinates of a padded tile; remap takes at most 32767
    columns per map row."""
    if u.shape[1] <= 32000:
        return cv2.remap(tile, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    n = u.size
    side = int(np.ceil(np.sqrt(n)))
    pad = side * side - n
    uu = np.concatenate([u.ravel(), np.zeros(pad, np.float32)]).reshape(side, side)
    vv = np.concatenate([v.ravel(), np.zeros(pad, np.float32)]).reshape(side, side)
    out = cv2.remap(tile, uu, vv, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return out.ravel()[:n].reshape(u.shape)


# ---------------------------------------------------------------------------- sensor noise
NORMAL_LEVELS = 1 << 16  # distinct values of gaussian_field (16 random bits per sample)


@functools.cache
def normal_table() -> np.ndarray:
    """(NORMAL_LEVELS,) float32: the standard normal's quantiles at the centres of equal
    probability bins, rescaled to unit variance (the bins' tails beyond 4.3 sigma are cut)."""
    inv = NormalDist().inv_cdf
    q = np.array([inv((i + 0.5) / NORMAL_LEVELS) for i in range(NORMAL_LEVELS)])
    return (q / np.sqrt(np.mean(q * q))).astype(np.float32)


def gaussian_field(rng: np.random.Generator, shape: tuple) -> np.ndarray:
    """Independent standard-normal float32 samples of ``shape`` (sensor noise): 16 random
    bits each, looked up in :func:`normal_table`. Four to five times faster than
    ``rng.standard_normal``. The values are quantised in bins of equal probability, at most
    0.004 sigma wide within 3 sigma: for the sensor's noise (sigma of a few grey levels) far
    below the one grey level the display quantises to."""
    n = int(np.prod(shape))
    bits = np.frombuffer(rng.bytes(2 * n), np.dtype("<u2"))
    return np.take(normal_table(), bits).reshape(shape)
