"""Snow masks: ``M_t = I_t − I_med`` for each static patch of a snow clip, and their statistics.

``I_med`` is the exact temporal median of the patch (:mod:`marinesnow.median`), rounded to
an integer for even N (halves up; for odd N it is exact). Masks are int16, signed
(``mode: signed``, the paper's equation) or with negative residuals clamped to 0
(``mode: positive``), stored losslessly as one ``(P, N, h, w, 3)`` int16 ``.npy`` per clip
(memory-mappable: the masks *are* the random-access store of the snow).

Statistics per mask, from the brightening ``Y(M_t)``, the mean of its three channels (the
same measure of a particle's contrast as the simulator's ground truth uses):

* ``snow_fraction``: fraction of pixels with ``Y > snow_threshold``;
* ``particles``: connected components (8-neighbour) of ``Y > snow_threshold / 2`` that reach
  ``Y > snow_threshold`` somewhere and are at least ``min_particle_area`` pixels big. The
  lower threshold keeps a particle whose rim dips under the threshold in one piece
  (hysteresis), so noise does not split it into several;
* ``leakage_rms``: RMS of ``M_t`` where nothing moves (pixels at least 2 px away from any snow
  pixel of that frame): background that leaked into the mask, plus sensor noise (its floor).
"""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..clips.video import read_frames
from ..config import section
from ..errors import UserError
from ..outputs import atomic_output, write_json
from .median import median_bounds, median_integer
from .patches import AutoSettings, analyse, check_boxes, choose_auto

MODES = ("signed", "positive")
log = logging.getLogger("marinesnow.masks")


@dataclass(frozen=True)
class MaskSettings:
    """The ``masks`` config section."""

    patch_size: tuple[int, int] = (183, 200)
    max_patches: int = 3
    mode: str = "signed"
    memory_mb: int = 1024
    snow_threshold: float = 12.0
    min_particle_area: int = 1
    analysis_frames: int = 600
    auto: AutoSettings = AutoSettings()

    @classmethod
    def from_config(cls, d: dict | None, where: str = "masks") -> MaskSettings:
        """From the config's ``masks`` section; missing keys take the schema's defaults."""
        d = section("masks", d, where)
        return cls(tuple(int(v) for v in d["patch_size"]), d["max_patches"], d["mode"], d["memory_mb"],
                   float(d["snow_threshold"]), d["min_particle_area"], d["analysis_frames"],
                   AutoSettings.from_config(d["auto"]))


def snow_mask(frame: np.ndarray, median: np.ndarray, mode: str = "signed") -> np.ndarray:
    """``M_t = I_t − I_med`` as int16 ``(h, w, 3)``; ``positive`` clamps negatives to 0.

    ``frame``: ``(h, w, 3)`` uint8; ``median``: ``(h, w, 3)`` int16 integer median.
    """
    m = np.subtract(frame, median, dtype=np.int16)
    if mode == "positive":
        np.maximum(m, 0, out=m)
    elif mode != "signed":
        raise ValueError(f"mode must be one of {', '.join(MODES)}, got {mode!r}")
    return m


def frame_statistics(mask: np.ndarray, threshold: float, min_area: int = 1) -> tuple[float, int, float]:
    """``(snow_fraction, particles, leakage_rms)`` of one ``(h, w, 3)`` int16 mask frame."""
    y = mask.mean(axis=2, dtype=np.float32)
    core = y > threshold
    count, labels, stats, _ = cv2.connectedComponentsWithStats((y > threshold / 2).astype(np.uint8),
                                                               connectivity=8)
    keep = np.zeros(count, bool)
    keep[labels[core]] = True
    keep[0] = False
    keep &= stats[:, cv2.CC_STAT_AREA] >= min_area
    particles = int(np.count_nonzero(keep))
    still = cv2.dilate(core.astype(np.uint8), np.ones((5, 5), np.uint8)) == 0
    if still.any():
        leak = float(np.sqrt(np.mean(mask[still].astype(np.float64) ** 2)))
    else:
        leak = float("nan")
    return float(core.mean()), particles, leak


def mask_statistics(masks: np.ndarray, threshold: float, min_area: int = 1) -> dict:
    """Per-frame and summary statistics of one mask sequence ``(N, h, w, 3)`` int16."""
    frac, parts, leak = [], [], []
    for m in masks:
        f, p, lk = frame_statistics(m, threshold, min_area)
        frac.append(round(f, 6))
        parts.append(p)
        leak.append(round(lk, 4) if math.isfinite(lk) else None)
    finite = [v for v in leak if v is not None]
    return {
        "snow_fraction_mean": float(np.mean(frac)),
        "particles_mean": float(np.mean(parts)),
        "leakage_rms_mean": float(np.mean(finite)) if finite else None,
        "snow_fraction": frac,
        "particles": parts,
        "leakage_rms": leak,
    }


def _crops(clip: Path, box) -> callable:
    x, y, w, h = box

    def source():
        for f in read_frames(clip):
            yield f.image[y:y + h, x:x + w]
    return source


def _checked(frames, n: int, clip: Path):
    """The frames, checking that there are exactly ``n`` (the sidecar's count)."""
    t = -1
    for t, f in enumerate(frames):
        if t >= n:
            raise UserError(clip, f"has more frames than the {n} of its sidecar")
        yield f
    if t + 1 != n:
        raise UserError(clip, f"decoded {t + 1} frames, its sidecar lists {n}")


def _decode_all(clip: Path, n: int) -> np.ndarray:
    out = None
    for t, f in enumerate(_checked((f.image for f in read_frames(clip)), n, clip)):
        if out is None:
            out = np.empty((n,) + f.shape, np.uint8)
        out[t] = f
    return out


def build_masks(clip: str | os.PathLike, sidecar: dict, patches, settings: MaskSettings,
                out_masks: str | os.PathLike, out_info: str | os.PathLike, out_median: str | os.PathLike,
                clip_id: str, where: str | None = None) -> dict:
    """Find or check the patches of one snow clip, compute medians and masks, write everything.

    ``patches``: ``"auto"`` or a list of ``[x, y, w, h]`` boxes. Writes ``out_masks``
    (``(P, N, h, w, 3)`` int16 ``.npy``), ``out_median`` (``(P, h, w, 3)`` float32 ``.npy``,
    the exact medians) and ``out_info`` (JSON: the boxes, every candidate's scores, the
    per-mask statistics). Raises :class:`UserError` naming the clip and the box for a box out
    of frame or not static, and when auto mode finds nothing usable.
    """
    clip = Path(clip)
    where = where or f"snow_clips.{clip_id}"
    n = int(sidecar["frame_count"])
    W, H = int(sidecar["width"]), int(sidecar["height"])
    budget = settings.memory_mb << 20
    # A clip that fits half the budget is decoded once and kept; a longer one is decoded for
    # the analysis, for the medians (per band of rows if need be) and for the masks.
    whole = _decode_all(clip, n) if n * H * W * 3 <= budget // 2 else None

    def frames():
        return iter(whole) if whole is not None else (f.image for f in read_frames(clip))

    step = max(1, math.ceil(n / max(1, settings.analysis_frames)))
    # Long clips are analysed on every step-th frame: the scores are temporal statistics.
    analysis = analyse((f for i, f in enumerate(frames()) if i % step == 0), settings.auto)
    if (analysis.width, analysis.height) != (W, H):
        raise UserError(clip, f"frames are {analysis.width}x{analysis.height}, its sidecar says {W}x{H}")
    if patches == "auto" or patches is None:
        chosen, candidates = choose_auto(analysis, settings.patch_size, settings.max_patches, settings.auto, where)
    else:
        chosen = check_boxes(analysis, [list(map(int, b)) for b in patches], settings.auto, where)
        candidates = chosen
    boxes = [c.box for c in chosen]
    w, h = boxes[0][2], boxes[0][3]
    log.info("%s: %d patch(es) of %dx%d: %s", clip_id, len(boxes), w, h, boxes)

    pairs = _median_pairs(clip, whole, frames, boxes, n, w, h, budget)
    medians, bounds = [], []
    for lo, hi in pairs:
        bounds.append(median_integer(lo, hi))
        medians.append((lo.astype(np.float32) + hi) / 2)

    with atomic_output(out_masks) as tmp:
        arr = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.int16, shape=(len(boxes), n, h, w, 3))
        for t, f in enumerate(_checked(frames(), n, clip)):
            for p, (x, y, _, _) in enumerate(boxes):
                arr[p, t] = snow_mask(f[y:y + h, x:x + w], bounds[p], settings.mode)
        arr.flush()
        stats = [mask_statistics(arr[p], settings.snow_threshold, settings.min_particle_area)
                 for p in range(len(boxes))]
        del arr
    with atomic_output(out_median) as tmp:
        np.save(tmp, np.stack(medians).astype(np.float32))

    info = {
        "clip": clip_id,
        "source": str(clip),
        "frame_count": n,
        "width": W,
        "height": H,
        "mode": settings.mode,
        "patch_size": [w, h],
        "selection": "auto" if patches in ("auto", None) else "config",
        "masks_file": str(out_masks),
        "median_file": str(out_median),
        "settings": {"snow_threshold": settings.snow_threshold, "min_particle_area": settings.min_particle_area,
                     "memory_mb": settings.memory_mb, "analysis_step": step,
                     "auto": {k: getattr(settings.auto, k) for k in settings.auto.__dataclass_fields__}},
        "patches": [{"id": f"{clip_id}/p{i}", "index": i, "box": list(c.box), "scores": c.to_json(),
                     "stats": s} for i, (c, s) in enumerate(zip(chosen, stats))],
        "candidates": [c.to_json() for c in candidates],
    }
    write_json(out_info, info)
    return info


def _median_pairs(clip: Path, whole, frames, boxes, n: int, w: int, h: int, budget: int) -> list:
    """``(lo, hi)`` median bounds of each patch: from the decoded clip, from one decode of the
    patch stacks if they fit half the budget, else streamed per band of rows."""
    if whole is not None:
        return [median_bounds(whole[:, y:y + h, x:x + w], budget_bytes=budget // 2) for x, y, _, _ in boxes]
    if len(boxes) * n * h * w * 3 <= budget // 2:
        # All patch stacks fit (with room for the median's scratch): one more decode.
        stacks = np.empty((len(boxes), n, h, w, 3), np.uint8)
        for t, f in enumerate(_checked(frames(), n, clip)):
            for p, (x, y, _, _) in enumerate(boxes):
                stacks[p, t] = f[y:y + h, x:x + w]
        return [median_bounds(stacks[p]) for p in range(len(boxes))]
    # Streamed: each patch's frames are decoded once per band of rows that fits the budget.
    return [median_bounds(_crops(clip, box), budget_bytes=budget, frame_count=n) for box in boxes]
