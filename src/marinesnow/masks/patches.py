"""Static patches of a snow clip: where the temporal median is the background.

A window qualifies when its background does not change (once sparse bright outliers, the
snow, are discounted) and it does contain snow. Scores are computed on a grey, downscaled
copy of the clip (``scale``), per pixel over time, then averaged over each window:

* ``change``: temporal median absolute deviation from the per-pixel median (grey levels).
  Snow at a pixel occupies a minority of frames, so it does not move the MAD; a moving
  camera or moving background does, everywhere.
* ``drift``: the largest difference between the medians of the clip's three thirds and the
  whole clip's median (grey levels): slow motion, illumination change, a settling camera.
* ``dark``: fraction of pixel-frames more than ``delta`` darker than the median. Snow only
  brightens; a darker passing object is foreground motion.
* ``snow``: fraction of pixel-frames more than ``delta`` brighter than the median, measured
  on block maxima (so a particle smaller than a block still shows).

A pixel *moves* when its ``change`` exceeds ``max_change`` or its ``drift`` exceeds
``max_drift``; ``moving`` is the fraction of a window's pixels that move (window means of
change and drift alone would let a small moving part hide in a large still window).
``static`` = moving <= max_moving and dark <= max_dark; a candidate is *usable* when static
and ``snow >= min_snow``. Auto mode keeps up to ``max_patches`` usable windows without
overlap: as many as a few greedy orders find, and of those the snowiest.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass

import cv2
import numpy as np

from ..errors import UserError
from .median import median_bounds, median_integer


@dataclass(frozen=True)
class AutoSettings:
    """The ``masks.auto`` config section (thresholds in grey levels / fractions)."""

    scale: int = 4
    stride: int = 16
    delta: float = 10.0
    max_change: float = 2.0
    max_drift: float = 3.0
    max_moving: float = 0.02
    max_dark: float = 0.01
    min_snow: float = 0.0005

    @classmethod
    def from_config(cls, d: dict | None) -> AutoSettings:
        d = dict(d or {})
        known = set(cls.__dataclass_fields__)
        return cls(**{k: v for k, v in d.items() if k in known})


@dataclass(frozen=True)
class Analysis:
    """Per-pixel score maps of a clip at ``1/scale`` resolution (float32 each, ``(h, w)``)."""

    scale: int
    width: int  # full-resolution frame size
    height: int
    frames: int
    change: np.ndarray
    drift: np.ndarray
    dark: np.ndarray
    snow: np.ndarray
    moving: np.ndarray


@dataclass(frozen=True)
class PatchScore:
    box: tuple[int, int, int, int]  # x, y, w, h at full resolution
    change: float
    drift: float
    moving: float
    dark: float
    snow: float
    static: bool
    usable: bool
    reasons: tuple[str, ...]

    def to_json(self) -> dict:
        d = asdict(self)
        d["box"] = list(self.box)
        d["reasons"] = list(self.reasons)
        return d


def grey_small(image: np.ndarray, scale: int) -> tuple[np.ndarray, np.ndarray]:
    """``(H, W, 3)`` uint8 RGB -> block mean and block max grey at ``1/scale``, uint8 each."""
    g = cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    if scale == 1:
        return g, g
    h, w = g.shape[0] // scale, g.shape[1] // scale
    g = g[: h * scale, : w * scale]
    mean = cv2.resize(g, (w, h), interpolation=cv2.INTER_AREA)
    mx = g.reshape(h, scale, w, scale).max(axis=(1, 3))
    return mean, mx


def analyse(frames: Iterable[np.ndarray], settings: AutoSettings) -> Analysis:
    """Score maps of a clip from its RGB frames (streamed once; keeps small grey copies)."""
    means, maxes, shape = [], [], None
    for f in frames:
        shape = f.shape
        m, x = grey_small(f, settings.scale)
        means.append(m)
        maxes.append(x)
    if not means:
        raise ValueError("no frames to analyse")
    g = np.stack(means)
    gx = np.stack(maxes)
    n = len(g)
    lo, hi = median_bounds(g)
    med = median_integer(lo, hi)
    dev = np.abs(g.astype(np.int16) - med).astype(np.uint8)
    change = median_bounds(dev)
    change = (change[0].astype(np.float32) + change[1]) / 2
    thirds = [g[i * n // 3:(i + 1) * n // 3] for i in range(3)] if n >= 3 else [g]
    drift = np.zeros(med.shape, np.float32)
    for part in thirds:
        plo, phi = median_bounds(part)
        drift = np.maximum(drift, np.abs((plo.astype(np.float32) + phi) / 2 - med))
    dark = (g.astype(np.int16) < med - settings.delta).mean(axis=0, dtype=np.float32)
    xlo, xhi = median_bounds(gx)
    snow = (gx.astype(np.int16) > median_integer(xlo, xhi) + settings.delta).mean(axis=0, dtype=np.float32)
    moving = ((change > settings.max_change) | (drift > settings.max_drift)).astype(np.float32)
    return Analysis(settings.scale, shape[1], shape[0], n, change, drift, dark, snow, moving)


def _window_means(maps: dict[str, np.ndarray], boxes_small: np.ndarray) -> dict[str, np.ndarray]:
    """Mean of each map over each ``[x0, y0, x1, y1)`` box (integral images)."""
    out = {}
    x0, y0, x1, y1 = boxes_small.T
    area = np.maximum((x1 - x0) * (y1 - y0), 1)
    for k, m in maps.items():
        s = cv2.integral(m.astype(np.float64))
        out[k] = (s[y1, x1] - s[y0, x1] - s[y1, x0] + s[y0, x0]) / area
    return out


def score_boxes(a: Analysis, boxes: Sequence[Sequence[int]], settings: AutoSettings) -> list[PatchScore]:
    """Scores of full-resolution ``[x, y, w, h]`` boxes (which must lie in the frame)."""
    if not boxes:
        return []
    b = np.asarray(boxes, np.int64)
    s = a.scale
    hs, ws = a.change.shape
    small = np.stack([b[:, 0] // s, b[:, 1] // s,
                      np.minimum(-(-(b[:, 0] + b[:, 2]) // s), ws), np.minimum(-(-(b[:, 1] + b[:, 3]) // s), hs)], 1)
    small[:, 2] = np.maximum(small[:, 2], small[:, 0] + 1)
    small[:, 3] = np.maximum(small[:, 3], small[:, 1] + 1)
    means = _window_means({"change": a.change, "drift": a.drift, "moving": a.moving, "dark": a.dark,
                           "snow": a.snow}, small)
    out = []
    for i, box in enumerate(b):
        v = {k: float(means[k][i]) for k in means}
        reasons = []
        if v["moving"] > settings.max_moving:
            reasons.append(f"background moves in {100 * v['moving']:.1f}% of the window (> max_moving "
                           f"{100 * settings.max_moving:g}%; mean change {v['change']:.2f}, drift {v['drift']:.2f})")
        if v["dark"] > settings.max_dark:
            reasons.append(f"dark motion {v['dark']:.4f} > max_dark {settings.max_dark}")
        static = not reasons
        if v["snow"] < settings.min_snow:
            reasons.append(f"snow {v['snow']:.5f} < min_snow {settings.min_snow}")
        out.append(PatchScore(tuple(int(t) for t in box), round(v["change"], 4), round(v["drift"], 4),
                              round(v["moving"], 5), round(v["dark"], 6), round(v["snow"], 6), static, not reasons, tuple(reasons)))
    return out


def candidate_boxes(width: int, height: int, w: int, h: int, stride: int) -> list[list[int]]:
    """Every ``w × h`` window on a ``stride`` grid, plus the ones flush with the right/bottom edge."""
    xs = sorted(set(range(0, width - w + 1, stride)) | {width - w})
    ys = sorted(set(range(0, height - h + 1, stride)) | {height - h})
    return [[x, y, w, h] for y in ys for x in xs]


def _overlaps(a, b) -> bool:
    return a[0] < b[0] + b[2] and b[0] < a[0] + a[2] and a[1] < b[1] + b[3] and b[1] < a[1] + a[3]


def choose_auto(a: Analysis, size: tuple[int, int], max_patches: int, settings: AutoSettings,
                where: str) -> tuple[list[PatchScore], list[PatchScore]]:
    """Auto mode: ``(chosen, candidates)``. Raises :class:`UserError` if nothing is usable."""
    w, h = size
    if w > a.width or h > a.height:
        raise UserError(where, f"masks.patch_size {w}x{h} is larger than the {a.width}x{a.height} frame")
    cands = score_boxes(a, candidate_boxes(a.width, a.height, w, h, settings.stride), settings)
    usable = [c for c in cands if c.usable]
    # Greedy selection in a few orders (most snow first; raster order from either corner,
    # which packs windows edge to edge); the most patches win, then the most snow.
    orders = [sorted(usable, key=lambda c: (-c.snow, c.moving, c.box[1], c.box[0])),
              sorted(usable, key=lambda c: (c.box[1], c.box[0])),
              sorted(usable, key=lambda c: (-c.box[1], -c.box[0]))]
    chosen: list[PatchScore] = []
    for order in orders:
        pick: list[PatchScore] = []
        for c in order:
            if len(pick) >= max_patches:
                break
            if not any(_overlaps(c.box, o.box) for o in pick):
                pick.append(c)
        if (len(pick), sum(c.snow for c in pick)) > (len(chosen), sum(c.snow for c in chosen)):
            chosen = pick
    chosen.sort(key=lambda c: (-c.snow, c.box[1], c.box[0]))
    if not chosen:
        best = min(cands, key=lambda c: (c.moving, c.dark, -c.snow))
        raise UserError(where, f"no static {w}x{h} window with snow in {len(cands)} candidates (best "
                               f"{best.box}: {'; '.join(best.reasons)}); list patch boxes or relax masks.auto")
    return chosen, cands


def check_boxes(a: Analysis, boxes: Sequence[Sequence[int]], settings: AutoSettings,
                where: str) -> list[PatchScore]:
    """Configured boxes: each must lie in the frame, be static, and all share one size."""
    for i, box in enumerate(boxes):
        x, y, w, h = (int(v) for v in box)
        if w < 1 or h < 1 or x + w > a.width or y + h > a.height:
            raise UserError(f"{where}.patches[{i}]", f"box {list(box)} lies outside the {a.width}x{a.height} frame")
    sizes = {(int(b[2]), int(b[3])) for b in boxes}
    if len(sizes) > 1:
        raise UserError(f"{where}.patches", f"boxes of one clip must share a size, got "
                                            f"{', '.join(f'{w}x{h}' for w, h in sorted(sizes))}")
    scores = score_boxes(a, boxes, settings)
    for i, s in enumerate(scores):
        if not s.static:
            raise UserError(f"{where}.patches[{i}]", f"box {list(s.box)} is not static: "
                                                     f"{'; '.join(r for r in s.reasons if not r.startswith('snow'))} "
                                                     "(choose a region without motion, or relax masks.auto)")
    return scores
