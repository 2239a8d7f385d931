"""Regions no method may change: what a camera burns into its footage (timestamp, depth, heading,
the operator's logo). ROV video nearly always carries such overlays; they are not the scene and
not snow, and a snow remover that touches them (a digit's bright stroke looks like a flake) does
harm the user sees at once. Inside each ``[x, y, w, h]`` box the enhanced frame is the input
frame, bit for bit, whatever the method (frame-window methods here; an external command's video
is composited after it ran, :func:`composite_video`).

Configured as ``enhance.keep`` (every evaluation sequence) or ``eval_sequences.<name>.keep`` (one
sequence; ``[]`` keeps nothing), and on the command line as ``marinesnow enhance --keep X,Y,W,H``.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import UserError
from .method import Method

Box = tuple[int, int, int, int]


def parse_box(text: str, where: str = "--keep") -> list[int]:
    """``"12,300,180,40"`` -> ``[12, 300, 180, 40]``."""
    parts = [p.strip() for p in text.split(",")]
    try:
        box = [int(p) for p in parts]
    except ValueError:
        box = []
    if len(box) != 4 or min(box) < 0:
        raise UserError(f"{where} {text}", "expected X,Y,W,H: four non-negative integers (pixels)")
    return box


def check_boxes(boxes: Sequence[Sequence[int]] | None, width: int, height: int, where: str) -> list[Box]:
    """``boxes`` as tuples, each checked to have an area and to lie inside a ``width`` x
    ``height`` frame; a bad one raises :class:`UserError` naming ``where[i]``."""
    out = []
    for i, b in enumerate(boxes or []):
        if len(b) != 4 or any(int(v) != v or v < 0 for v in b):
            raise UserError(f"{where}[{i}]", f"expected [x, y, w, h] in pixels, got {list(b)}")
        x, y, w, h = (int(v) for v in b)
        if w == 0 or h == 0:
            raise UserError(f"{where}[{i}]", f"box {[x, y, w, h]} has no area")
        if x + w > width or y + h > height:
            raise UserError(f"{where}[{i}]", f"box {[x, y, w, h]} is outside the {width}x{height} frame")
        out.append((x, y, w, h))
    return out


def paste(result: np.ndarray, frame: np.ndarray, boxes: Sequence[Box]) -> np.ndarray:
    """``result`` with ``frame``'s pixels inside the boxes (a copy when there are boxes)."""
    if not boxes:
        return result
    out = np.array(result, copy=True)
    for x, y, w, h in boxes:
        out[y:y + h, x:x + w] = frame[y:y + h, x:x + w]
    return out


def keeping(method: Method, boxes: Sequence[Box]) -> Method:
    """``method`` whose output is the window's centre frame inside ``boxes``."""
    if not boxes:
        return method
    boxes = list(boxes)

    def fn(window, indices=None):
        return paste(method(window, indices), window[len(window) // 2], boxes)

    return Method(method.name, method.window, fn, indexed=True)


def composite_video(enhanced: str | Path, source: str | Path, out: str | Path, boxes: Sequence[Box],
                    fps=None) -> int:
    """Write ``out`` (FFV1): ``enhanced``'s frames with ``source``'s pixels inside ``boxes``.

    For methods that write whole videos (``external``); both videos must have the same frames.
    Returns the frame count.
    """
    from ..clips.video import VideoWriter, probe, read_frames

    info = probe(source, fps)
    with VideoWriter(out, info.fps) as w:
        src = read_frames(source, fps=info.fps)
        for f in read_frames(enhanced):
            s = next(src, None)
            if s is None:
                raise UserError(enhanced, f"has more frames than {source}")
            w.write(paste(f.image, s.image, boxes))
        if next(src, None) is not None:
            raise UserError(enhanced, f"has fewer frames than {source}")
        return w.count
