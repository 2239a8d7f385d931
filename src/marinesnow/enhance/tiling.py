"""Tile-by-tile inference with feathered blending, so memory does not grow with resolution.

A frame of any size is covered by ``tile``×``tile`` windows overlapping by at least
``overlap`` pixels; each window of the ``T``-frame input is enhanced on its own (in batches),
and the outputs are blended with weights that ramp linearly across the middle of each
overlap (and stay 1 at the frame border), so there are no seams: a model whose receptive field
the overlap covers gives the untiled result; BVI-Mamba's 2-D selective scan runs along flattened
rows of the whole tile, so its tiles differ from one pass by up to about a grey level (0.8
measured at the schema's 448/192 on a 640x360 frame, ``tests/workflow/test_demo.py``; a wider
overlap does not shrink it). Tiles inside the frame see
their neighbours' pixels; at the frame's own edge :func:`reflect_border` gives the model mirrored
context (``border``), so the outermost pixels are not where its zero padding begins.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import torch
import torch.nn.functional as F


def reflect_border(frames: torch.Tensor, border: int, multiple: int = 1) -> tuple[torch.Tensor, tuple]:
    """``frames`` ``(..., H, W)`` mirrored at least ``border`` pixels out on every side (the edge
    pixel not repeated, NumPy's ``reflect``), and further, split evenly, up to the next multiple
    of ``multiple`` (the size a model pads its input to anyway); and the box ``(top, left, H, W)``
    that :func:`crop_border` cuts back out. A side mirrors at most ``size - 1`` pixels, which a
    reflection allows; ``border`` 0 leaves the frames as they are.

    Why: a network zero-pads at its input's edge (and BVI-Mamba replicates the edge up to its
    multiple), so pixels within its receptive field of the frame's border see an edge that is
    not in the scene. The hard-negative candidate changed snow-free frames only there (0.021 %
    of pixels, a 32-px spot at the right edge and the timestamp at the top); mirrored 8 or 16 px
    out and on to its multiple (32) it changed 0.0043 %. Filling the multiple by mirroring, not
    replication, makes the border nearly free where the frame is padded to the multiple anyway.
    """
    h, w = frames.shape[-2:]
    if int(border) <= 0:
        return frames, (0, 0, h, w)

    def sides(n: int) -> tuple[int, int]:
        total = -(-(n + 2 * int(border)) // multiple) * multiple - n
        return min(total // 2, n - 1), min(total - total // 2, n - 1)

    (top, bottom), (left, right) = sides(h), sides(w)
    padded = F.pad(frames.reshape(-1, 1, h, w), (left, right, top, bottom), mode="reflect")
    return padded.reshape((*frames.shape[:-2], *padded.shape[-2:])), (top, left, h, w)


def crop_border(x: torch.Tensor, box: tuple) -> torch.Tensor:
    """``x`` ``(..., H', W')`` cut to ``box`` ``(top, left, H, W)`` (from :func:`reflect_border`)."""
    top, left, h, w = box
    return x[..., top:top + h, left:left + w]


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


def blend(run_chunk: Callable[[int, list[tuple[int, int]]], torch.Tensor], h: int, w: int, tile: int,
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
                overlap: int, batch: int = 4, feather: bool = True, border: int = 0,
                multiple: int = 1) -> torch.Tensor:
    """Apply ``fn`` to ``frames`` ``(T, C, H, W)`` tile by tile; return ``(C_out, H, W)`` float32.
    ``feather=False``: hard cuts between tiles (for comparison only). ``border``, ``multiple``:
    the frames are first mirrored out (:func:`reflect_border`), the tiles cover the larger
    frame, and the output is cropped back.

    ``fn`` takes ``(B, T, C, h, w)`` and returns ``(B, C_out, h, w)``.
    """
    frames, box = reflect_border(frames, border, multiple)
    _, _, h, w = frames.shape
    th, tw = min(tile, h), min(tile, w)

    def run_chunk(_k, chunk):
        return fn(torch.stack([frames[:, :, y:y + th, x:x + tw] for y, x in chunk]))

    return crop_border(blend(run_chunk, h, w, tile, overlap, batch, frames.device, feather), box)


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
