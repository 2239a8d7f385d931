"""Tile-by-tile inference with feathered blending, so memory does not grow with resolution.

A frame of any size is covered by ``tile``×``tile`` windows overlapping by at least
``overlap`` pixels; each window of the ``T``-frame input is enhanced on its own (in batches),
and the outputs are blended with weights that ramp linearly across the middle of each
overlap (and stay 1 at the frame border), so there are no seams.
"""

from __future__ import annotations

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


def _ramp(length: int, lo_edge: bool, hi_edge: bool, overlap: int) -> np.ndarray:
    """1-D blending weights of one tile side by side with its neighbours.

    Along an edge shared with a neighbour, the outer quarter of the overlap gets weight 0
    (those pixels lack context beyond the tile), the middle half ramps linearly to 1, so
    two neighbours' weights sum to 1 across the overlap. A model whose receptive field is
    within a quarter of the overlap therefore gives exactly its untiled output.
    """
    w = np.ones(length, np.float32)
    margin = overlap // 4
    blend = max(1, overlap - 2 * margin)
    ramp = np.concatenate([np.zeros(margin, np.float32),
                           (np.arange(blend, dtype=np.float32) + 0.5) / blend])[:length]
    if lo_edge and overlap:
        w[: len(ramp)] = np.minimum(w[: len(ramp)], ramp)
    if hi_edge and overlap:
        w[length - len(ramp):] = np.minimum(w[length - len(ramp):], ramp[::-1])
    return w


def tiled_apply(fn: Callable[[torch.Tensor], torch.Tensor], frames: torch.Tensor, tile: int,
                overlap: int, batch: int = 4) -> torch.Tensor:
    """Apply ``fn`` to ``frames`` ``(T, C, H, W)`` tile by tile; return ``(C_out, H, W)`` float32.

    ``fn`` takes ``(B, T, C, h, w)`` and returns ``(B, C_out, h, w)``.
    """
    _, _, h, w = frames.shape
    ys, xs = tile_starts(h, tile, overlap), tile_starts(w, tile, overlap)
    th, tw = min(tile, h), min(tile, w)
    boxes = [(y, x) for y in ys for x in xs]
    acc = None
    weight = torch.zeros((1, h, w), dtype=torch.float32, device=frames.device)
    for b0 in range(0, len(boxes), batch):
        chunk = boxes[b0:b0 + batch]
        inp = torch.stack([frames[:, :, y:y + th, x:x + tw] for y, x in chunk])
        out = fn(inp).float()
        if acc is None:
            acc = torch.zeros((out.shape[1], h, w), dtype=torch.float32, device=frames.device)
        for (y, x), o in zip(chunk, out):
            wy = _ramp(th, y > 0, y + th < h, overlap)
            wx = _ramp(tw, x > 0, x + tw < w, overlap)
            wt = torch.from_numpy(np.outer(wy, wx)).to(frames.device)[None]
            acc[:, y:y + th, x:x + tw] += o * wt
            weight[:, y:y + th, x:x + tw] += wt
    return acc / weight


def model_method(name: str, spec: dict):
    """The ``model`` enhancement method: a trained checkpoint, run tile by tile."""
    from .enhance import Method
    from .models.checkpoint import load_model

    device = torch.device(spec.get("device") or ("cuda" if torch.cuda.is_available() else "cpu"))
    model = load_model(spec["checkpoint"], map_location=device).eval().to(device)
    t = int(getattr(model, "num_frames", spec.get("frames", 5)))
    tile, overlap, batch = int(spec.get("tile", 512)), int(spec.get("overlap", 32)), int(spec.get("batch", 4))
    amp = device.type == "cuda"
    amp_dtype = torch.bfloat16 if amp and torch.cuda.is_bf16_supported() else torch.float16

    def run(window: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(window).to(device).permute(0, 3, 1, 2).float() / 127.5 - 1.0
        with torch.inference_mode(), torch.autocast(device.type, dtype=amp_dtype, enabled=amp):
            y = tiled_apply(model, x, tile, overlap, batch)
        img = ((y.clamp(-1, 1) + 1.0) * 127.5).round().to(torch.uint8)
        return img.permute(1, 2, 0).cpu().numpy()

    return Method(name, t, run)
