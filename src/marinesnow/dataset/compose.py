"""Composition of pseudo-ground-truth pairs: real snow over minimal-snow reference frames.

The paper's equation, per frame ``j`` of a sequence::

    I_snow_j = clip(I_GT_{t'}(x + Δx, y + Δy) + M_t, 0, 255)

``I_GT_{t'}`` is frame ``t' = clean_start + j`` of a clean clip, cropped at the offset
``(Δx, Δy)`` (fixed within a sequence) to the mask's size; ``M_t`` is frame ``t`` of a snow
mask sequence (signed int16, ``I_t − I_med`` of a static patch), ``t`` following a sliding
window from ``mask_start``; a mask sequence shorter than the reference continues as
configured (``pingpong``: back and forth, ``loop``: from the start again, ``none``: not
allowed).

:func:`plan_sequence` draws one sequence's choices from a seeded generator; it only needs
clip metadata (frame counts and sizes), so a whole dataset can be planned without pixels.
"""

from __future__ import annotations

from collections.abc import Sequence as Seq
from dataclasses import dataclass

import cv2
import numpy as np

CONTINUATIONS = ("pingpong", "loop", "none")


@dataclass(frozen=True)
class ClipMeta:
    """What planning needs of a clip: an id, its frame count and frame size in pixels."""

    id: str
    frame_count: int
    width: int
    height: int


@dataclass(frozen=True)
class SequencePlan:
    """One composed sequence: which clean clip and mask, from where, at which offset.

    ``length`` frames; frame ``j`` uses clean frame ``clean_start + j`` and mask frame
    ``mask_frame_index(j, mask_start, mask_length, continuation)``; the clean frame is cropped
    at ``(dx, dy)`` to ``width × height`` (the mask's size).
    """

    clean_clip: str
    clean_start: int
    mask: str
    mask_start: int
    mask_length: int
    continuation: str
    dx: int
    dy: int
    width: int
    height: int
    length: int

    def clean_frames(self, j: np.ndarray | int) -> np.ndarray | int:
        return self.clean_start + j

    def mask_frames(self, j: np.ndarray | int) -> np.ndarray | int:
        return mask_frame_index(j, self.mask_start, self.mask_length, self.continuation)


def mask_frame_index(j, start: int, length: int, continuation: str):
    """The mask frame for sequence frame ``j`` (int or int array): window ``start + j``.

    Past the end of the mask sequence: ``pingpong`` runs back and forth
    (0, 1, …, L−1, L−2, …, 1, 0, 1, …), ``loop`` wraps to 0, ``none`` raises ``ValueError``.
    """
    u = np.asarray(start + np.asarray(j), dtype=np.int64)
    if np.any(u < 0):
        raise ValueError("negative mask frame position")
    if continuation == "loop":
        r = u % length
    elif continuation == "pingpong":
        if length == 1:
            r = np.zeros_like(u)
        else:
            period = 2 * (length - 1)
            r = u % period
            r = np.where(r < length, r, period - r)
    elif continuation == "none":
        if np.any(u >= length):
            raise ValueError(f"mask frame {int(u.max())} is beyond the mask sequence of {length} frames "
                             "(continuation 'none')")
        r = u
    else:
        raise ValueError(f"continuation must be one of {', '.join(CONTINUATIONS)}, got {continuation!r}")
    return int(r) if np.ndim(r) == 0 else r


def compose_pair(clean_frame: np.ndarray, mask: np.ndarray, dx: int, dy: int) -> tuple[np.ndarray, np.ndarray]:
    """One pair: ``(snowy, clean)``, both ``(h, w, 3)`` uint8.

    ``clean_frame``: ``(H, W, 3)`` uint8 reference frame; ``mask``: ``(h, w, 3)`` signed
    integer snow mask; ``(dx, dy)``: the crop offset, ``0 <= dx <= W − w``, ``0 <= dy <= H − h``.
    ``snowy = clip(clean_frame[dy:dy+h, dx:dx+w] + mask, 0, 255)``.
    """
    h, w = mask.shape[:2]
    H, W = clean_frame.shape[:2]
    if not (0 <= dx <= W - w and 0 <= dy <= H - h):
        raise ValueError(f"offset ({dx}, {dy}) puts a {w}x{h} mask outside the {W}x{H} frame")
    crop = clean_frame[dy:dy + h, dx:dx + w]
    return add_snow(crop, mask), np.ascontiguousarray(crop)


def add_snow(clean: np.ndarray, mask: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
    """``clip(clean + mask, 0, 255)`` as uint8; ``clean`` uint8, ``mask`` int16, same shape."""
    if clean.shape != mask.shape:
        raise ValueError(f"clean {clean.shape} and mask {mask.shape} differ in shape")
    if clean.ndim == 3 and clean.shape[2] <= 4 and clean.dtype == np.uint8 and mask.dtype == np.int16:
        # OpenCV's saturating mixed-type add is the same arithmetic in one pass (1.6x numpy's
        # add + clip + cast, which the Dataset's rate depends on).
        if out is None:
            out = np.empty(clean.shape, np.uint8)
        return cv2.add(clean, mask, dst=out, dtype=cv2.CV_8U)
    s = np.add(clean, mask, dtype=np.int16)
    np.clip(s, 0, 255, out=s)
    if out is None:
        return s.astype(np.uint8)
    np.copyto(out, s, casting="unsafe")
    return out


def plan_sequence(rng: np.random.Generator, clean: Seq[ClipMeta], masks: Seq[ClipMeta], length: int,
                  continuation: str = "pingpong") -> SequencePlan:
    """Draw one sequence: a mask, a clean clip that can host it, starts and an offset.

    The mask is drawn uniformly from ``masks`` that are long enough (any, unless
    ``continuation == 'none'``); the clean clip uniformly from those with at least ``length``
    frames and at least the mask's size; ``clean_start`` uniformly from
    ``[0, frame_count − length]``; ``mask_start`` from ``[0, max(mask_length − length, 0)]``
    (a sliding window that fits when the mask is long enough); ``dx`` from ``[0, W − w]`` and
    ``dy`` from ``[0, H − h]``. Raises ``ValueError`` when nothing fits.
    """
    if length < 1:
        raise ValueError(f"sequence length must be >= 1, got {length}")
    if continuation not in CONTINUATIONS:
        raise ValueError(f"continuation must be one of {', '.join(CONTINUATIONS)}, got {continuation!r}")
    usable = [m for m in masks if m.frame_count >= (length if continuation == "none" else 1)]
    if not usable:
        raise ValueError(f"no mask sequence has the {length} frames a sequence needs (continuation 'none')")
    # Only masks that some clean clip can host; otherwise the draw could dead-end.
    hosts = [[c for c in clean if c.frame_count >= length and c.width >= m.width and c.height >= m.height]
             for m in usable]
    choices = [(m, h) for m, h in zip(usable, hosts) if h]
    if not choices:
        raise ValueError(f"no clean clip has {length} frames and the size of a mask "
                         f"({', '.join(sorted({f'{m.width}x{m.height}' for m in masks}))})")
    m, cs = choices[int(rng.integers(len(choices)))]
    c = cs[int(rng.integers(len(cs)))]
    clean_start = int(rng.integers(c.frame_count - length + 1))
    mask_start = int(rng.integers(max(m.frame_count - length, 0) + 1))
    dx = int(rng.integers(c.width - m.width + 1))
    dy = int(rng.integers(c.height - m.height + 1))
    return SequencePlan(c.id, clean_start, m.id, mask_start, m.frame_count, continuation, dx, dy,
                        m.width, m.height, length)
