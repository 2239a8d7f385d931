"""Tile-by-tile inference with feathered blending, so memory does not grow with resolution.

A frame of any size is covered by ``tile``×``tile`` windows overlapping by at least
``overlap`` pixels; each window of the ``T``-frame input is enhanced on its own (in batches),
and the outputs are blended with weights that ramp linearly across the middle of each
overlap (and stay 1 at the frame border), so there are no seams.
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Callable

import numpy as np
import torch


def tile_starts(size: int, tile: int, overlap: int) -> list[int]:
    """Start offsets of tiles covering ``[0, size)``, neighbours overlapping by >= ``overlap``."""
    if tile >= size:
        return [0]
    if overlap >= tile:
        raise ValueError(f"overlap {overlap} must be smaller than the tile {tile}")
    n = math.ceil((size - overlap) / (tile - overlap))
    # Spread the tiles evenly: the last one ends at the border, overlaps never shrink.
    return [round(i * (size - tile) / (n - 1)) for i in range(n)] if n > 1 else [0]


def _ramp(length: int, lo_edge: bool, hi_edge: bool, overlap: int, feather: bool = True) -> np.ndarray:
    """1-D blending weights of one tile side by side with its neighbours.

    ``feather=False`` gives hard cuts instead (each tile owns its half of an overlap outright):
    the peer that the seam measurements compare feathering with.

    Along an edge shared with a neighbour, the outer quarter of the overlap gets weight 0
    (those pixels lack context beyond the tile), the middle half ramps linearly to 1, so
    two neighbours' weights sum to 1 across the overlap. A model whose receptive field is
    within a quarter of the overlap therefore gives exactly its untiled output.
    """
    w = np.ones(length, np.float32)
    if not feather:
        if lo_edge:
            w[: overlap // 2] = 0
        if hi_edge:
            w[length - (overlap - overlap // 2):] = 0
        return w
    margin = overlap // 4
    blend = max(1, overlap - 2 * margin)
    ramp = np.concatenate([np.zeros(margin, np.float32),
                           (np.arange(blend, dtype=np.float32) + 0.5) / blend])[:length]
    if lo_edge and overlap:
        w[: len(ramp)] = np.minimum(w[: len(ramp)], ramp)
    if hi_edge and overlap:
        w[length - len(ramp):] = np.minimum(w[length - len(ramp):], ramp[::-1])
    return w


def tile_boxes(h: int, w: int, tile: int, overlap: int) -> tuple[list[tuple[int, int]], int, int]:
    """The tiles' top-left corners ``(y, x)`` and their common size ``(th, tw)`` for an ``h×w`` frame."""
    boxes = [(y, x) for y in tile_starts(h, tile, overlap) for x in tile_starts(w, tile, overlap)]
    return boxes, min(tile, h), min(tile, w)


def _blend(run_chunk: Callable[[int, list[tuple[int, int]]], torch.Tensor], h: int, w: int, tile: int,
           overlap: int, batch: int, device, feather: bool = True) -> torch.Tensor:
    """Feathered blending of ``run_chunk(k, boxes)`` → ``(len(boxes), C_out, th, tw)`` over the
    ``k``-th batch of tiles; returns ``(C_out, h, w)`` float32."""
    boxes, th, tw = tile_boxes(h, w, tile, overlap)
    acc = None
    weight = torch.zeros((1, h, w), dtype=torch.float32, device=device)
    for k, b0 in enumerate(range(0, len(boxes), batch)):
        chunk = boxes[b0:b0 + batch]
        out = run_chunk(k, chunk).float()
        if acc is None:
            acc = torch.zeros((out.shape[1], h, w), dtype=torch.float32, device=device)
        for (y, x), o in zip(chunk, out):
            wy = _ramp(th, y > 0, y + th < h, overlap, feather)
            wx = _ramp(tw, x > 0, x + tw < w, overlap, feather)
            wt = torch.from_numpy(np.outer(wy, wx)).to(device)[None]
            acc[:, y:y + th, x:x + tw] += o * wt
            weight[:, y:y + th, x:x + tw] += wt
    return acc / weight


def tiled_apply(fn: Callable[[torch.Tensor], torch.Tensor], frames: torch.Tensor, tile: int,
                overlap: int, batch: int = 4, feather: bool = True) -> torch.Tensor:
    """Apply ``fn`` to ``frames`` ``(T, C, H, W)`` tile by tile; return ``(C_out, H, W)`` float32.
    ``feather=False``: hard cuts between tiles (for comparison only).

    ``fn`` takes ``(B, T, C, h, w)`` and returns ``(B, C_out, h, w)``.
    """
    _, _, h, w = frames.shape
    th, tw = min(tile, h), min(tile, w)

    def run_chunk(_k, chunk):
        return fn(torch.stack([frames[:, :, y:y + th, x:x + tw] for y, x in chunk]))

    return _blend(run_chunk, h, w, tile, overlap, batch, frames.device, feather)


class StreamingTiledModel:
    """A BVI-Mamba over the windows of one video, tile by tile, each frame's features computed once.

    Call it with consecutive windows ``(T, C, H, W)`` (float, the model's range) and their
    frame indices (``windows(..., indices=True)``); it returns ``(C, H, W)`` float32, equal to
    ``tiled_apply(model, window, …)`` up to float rounding. Per batch of tiles it keeps the
    :meth:`~marinesnow.models.bvimamba.BVIMamba.frame_features` of the frames of the current
    window and drops those of frames that left it, so memory is bounded by ``T`` frames'
    features, whatever the video's length. A cached frame whose pixels differ from the frame
    now given under its index (another video through the same method) is computed afresh.
    """

    def __init__(self, model, tile: int, overlap: int, batch: int = 1):
        self.model, self.tile, self.overlap, self.batch = model, tile, overlap, batch
        self.cache: dict[int, dict[int, list[torch.Tensor]]] = {}  # frame index -> tile batch -> features
        self.fingerprints: dict[int, tuple] = {}
        self.computed = 0  # frame-feature computations (per tile batch), for tests and logs

    def __call__(self, window: torch.Tensor, indices) -> torch.Tensor:
        indices = [int(i) for i in indices]
        if len(indices) != window.shape[0]:
            raise ValueError(f"{len(indices)} indices for a window of {window.shape[0]} frames")
        keep = set(indices)
        for t, j in enumerate(indices):
            fp = (tuple(window.shape[1:]), float(window[t].double().sum()))
            if self.fingerprints.get(j) != fp:
                self.cache.pop(j, None)
                self.fingerprints[j] = fp
        for j in [j for j in self.fingerprints if j not in keep]:  # frames that left the window
            self.cache.pop(j, None)
            del self.fingerprints[j]
        _, _, h, w = window.shape
        th, tw = min(self.tile, h), min(self.tile, w)
        centre = len(indices) // 2

        def tiles(t, chunk):
            return torch.stack([window[t, :, y:y + th, x:x + tw] for y, x in chunk])

        def run_chunk(k, chunk):
            feats = []
            for t, j in enumerate(indices):
                per_frame = self.cache.setdefault(j, {})
                if k not in per_frame:
                    per_frame[k] = self.model.frame_features(tiles(t, chunk))
                    self.computed += 1
                feats.append(per_frame[k])
            return self.model.forward_features(feats, tiles(centre, chunk))

        return _blend(run_chunk, h, w, self.tile, self.overlap, self.batch, window.device)


def _keep_freed_memory() -> None:
    """Ask glibc to keep freed memory for reuse instead of returning it to the system.

    By default glibc hands every freed block above its mmap threshold (≤ 32 MB) back to the
    kernel, so each of the model's large temporaries is paid for again in page faults on fresh
    zeroed pages; on the CPU, keeping them (no mmap, a 1 GiB trim threshold) was measured
    15-20% faster per tile. The peak memory is what it was; a no-op where libc is not glibc.
    """
    try:
        libc = ctypes.CDLL("libc.so.6")
        M_TRIM_THRESHOLD, M_MMAP_MAX = -1, -4
        libc.mallopt(M_MMAP_MAX, 0)
        libc.mallopt(M_TRIM_THRESHOLD, 1 << 30)
    except (OSError, AttributeError):
        pass


def model_method(name: str, spec: dict):
    """The ``model`` enhancement method: a trained checkpoint, run tile by tile.

    ``cache`` (default true): reuse each frame's features across the windows it is part of
    (:class:`StreamingTiledModel`); false runs the whole model on every window.
    """
    from .enhance import Method
    from .models.checkpoint import load_model

    device = torch.device(spec.get("device") or ("cuda" if torch.cuda.is_available() else "cpu"))
    if device.type == "cpu":
        _keep_freed_memory()
    model = load_model(spec["checkpoint"], map_location=device).eval().to(device)
    t = int(getattr(model, "num_frames", spec.get("frames", 5)))
    tile, overlap, batch = int(spec.get("tile", 512)), int(spec.get("overlap", 32)), int(spec.get("batch", 4))
    cache = bool(spec.get("cache", True))
    amp = device.type == "cuda"
    amp_dtype = torch.bfloat16 if amp and torch.cuda.is_bf16_supported() else torch.float16
    stream = StreamingTiledModel(model, tile, overlap, batch) if cache else None

    def run(window: np.ndarray, indices=None) -> np.ndarray:
        x = torch.from_numpy(window).to(device).permute(0, 3, 1, 2).float() / 127.5 - 1.0
        with torch.inference_mode(), torch.autocast(device.type, dtype=amp_dtype, enabled=amp):
            if stream is not None and indices is not None:
                y = stream(x, indices)
            else:
                y = tiled_apply(model, x, tile, overlap, batch)
        img = ((y.clamp(-1, 1) + 1.0) * 127.5).round().to(torch.uint8)
        return img.permute(1, 2, 0).cpu().numpy()

    return Method(name, t, run, indexed=stream is not None)


def seam_step(diff: torch.Tensor, reference: torch.Tensor, tile: int, overlap: int) -> float:
    """How visible the tile borders are: the largest step that tiling adds between neighbouring
    columns (rows) inside an overlap, relative to the image's own typical step.

    ``diff`` ``(C, H, W)`` is the tiled output minus the untiled ``reference``. Per border
    between neighbouring tiles: the step of ``diff`` between neighbouring columns (rows),
    averaged along the border, its largest value within the overlap; divided by the median
    over the frame of the same step of ``reference``. A hard cut between two tiles whose
    outputs differ shows there as one large step; feathering spreads it over the ramp.
    """
    worst = 0.0
    for axis in (2, 1):
        starts = tile_starts(diff.shape[axis], tile, overlap)
        t = min(tile, diff.shape[axis])
        other = tuple(d for d in (0, 1, 2) if d != axis)
        step = diff.diff(dim=axis).abs().mean(dim=other)
        typical = float(reference.diff(dim=axis).abs().mean(dim=other).median())
        for a, b in zip(starts, starts[1:]):
            worst = max(worst, float(step[b:a + t - 1].max()) / max(typical, 1e-12))
    return worst
