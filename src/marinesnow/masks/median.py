"""The exact per-pixel, per-channel temporal median of N uint8 frames, in row bands.

``numpy.median(stack, axis=0)`` partitions every pixel's N values: a gather across frames
per pixel, slow and with a float64 copy of the stack. Here the median of each pixel is found
by *radix selection on the bits of the value*: eight passes decide bit 7 down to bit 0 of the
k-th smallest value, each pass one vectorised comparison of a band of the stack with a
per-pixel candidate and a count along the frame axis. The work is 8 compare-and-count passes
over data that stays in cache (a band of a few thousand pixels of all N frames), so the cost
is a small multiple of reading the bytes once, and the result is exact (no binning).

Frames come either as an array ``(N, H, ...)`` (in memory, a ``numpy.memmap`` or a strided
view such as a patch of a frame store) or as a *frame source*: a zero-argument callable that
returns a fresh iterator of ``(H, ...)`` frames, e.g. decoding a clip. A source is streamed
once per band of rows; the band height is chosen so that one band of all N frames fits the
memory budget, so N full frames are never held unless the budget allows it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable

import numpy as np

#: Columns per inner chunk are chosen so that one chunk of all N frames is about this big:
#: it and its comparison mask stay in a core's L2 cache across the eight passes.
_CACHE_BYTES = 1 << 19
#: uint8 counts are exact for up to 255 frames; longer stacks are counted in groups.
_GROUP = 255

FrameSource = Callable[[], Iterable[np.ndarray]]


def median_bounds(frames: np.ndarray | FrameSource, budget_bytes: int = 1 << 30,
                  progress: Callable[[int], None] | None = None,
                  frame_count: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The two middle order statistics of every pixel: ``(lo, hi)``, each ``(H, ...)`` uint8.

    ``lo`` is the ⌊(N−1)/2⌋-th smallest value (0-based) and ``hi`` the ⌊N/2⌋-th, so for odd N
    ``lo == hi`` is the median and for even N the median is ``(lo + hi) / 2``.

    ``frames``: ``(N, H, ...)`` uint8 array, or a callable returning a fresh iterable of
    ``(H, ...)`` uint8 frames (called once per band of rows). ``budget_bytes`` bounds the
    band buffer: ``N × rows × row_bytes`` plus the cache-sized working set. ``progress``, if
    given, is called with the number of rows finished after each band.

    Raises ``ValueError`` for non-uint8 input, an empty stack, frames of different shapes, or
    a budget smaller than one row of all N frames.

    For a source, ``frame_count`` (if known) saves the pass that would otherwise count the
    frames; a source that then yields another number of frames is an error.
    """
    if callable(frames) and not isinstance(frames, np.ndarray):
        return _median_bounds_stream(frames, budget_bytes, progress, frame_count)
    stack = np.asarray(frames) if not isinstance(frames, np.ndarray) else frames
    if stack.dtype != np.uint8:
        raise ValueError(f"frames must be uint8, got {stack.dtype}")
    if stack.ndim < 2 or stack.shape[0] == 0:
        raise ValueError(f"frames must be a non-empty (N, H, ...) stack, got shape {stack.shape}")
    n, h = stack.shape[:2]
    row_bytes = int(np.prod(stack.shape[2:], dtype=np.int64))
    lo = np.empty(stack.shape[1:], np.uint8)
    hi = np.empty(stack.shape[1:], np.uint8)
    if _frames_contiguous(stack):
        # Each frame is one contiguous block: select on views, no band copy at all.
        flat = stack.reshape(n, -1) if stack.flags.c_contiguous else \
            np.lib.stride_tricks.as_strided(stack, (n, h * row_bytes), (stack.strides[0], 1))
        _select(flat, lo.reshape(-1), hi.reshape(-1), _Work(n, h * row_bytes))
        if progress is not None:
            progress(h)
        return lo, hi
    if stack.ndim >= 3 and _frames_contiguous(stack[:, :1]):
        # A patch of a frame store: each row is contiguous, so rows are selected as views.
        work = _Work(n, row_bytes)
        for r in range(h):
            row = np.lib.stride_tricks.as_strided(stack[:, r], (n, row_bytes), (stack.strides[0], 1))
            _select(row, lo[r].reshape(-1), hi[r].reshape(-1), work)
            if progress is not None and (r + 1 == h or (r + 1) % 64 == 0):
                progress(64 if (r + 1) % 64 == 0 else (r + 1) % 64)
        return lo, hi
    rows, work = _plan(n, h, row_bytes, budget_bytes)
    buf = np.empty((n, rows) + stack.shape[2:], np.uint8)
    for r0 in range(0, h, rows):
        r1 = min(h, r0 + rows)
        band = buf[:, : r1 - r0]
        np.copyto(band, stack[:, r0:r1])
        _select(band.reshape(n, -1), lo[r0:r1].reshape(-1), hi[r0:r1].reshape(-1), work)
        if progress is not None:
            progress(r1 - r0)
    return lo, hi


def median_frame(frames: np.ndarray | FrameSource, budget_bytes: int = 1 << 30,
                 progress: Callable[[int], None] | None = None, frame_count: int | None = None) -> np.ndarray:
    """The temporal median ``(H, ...)`` float64, equal to ``numpy.median(frames, axis=0)``.

    For even N it is the mean of the two middle values (a whole or half integer, exact in
    float64). Arguments as for :func:`median_bounds`.
    """
    lo, hi = median_bounds(frames, budget_bytes, progress, frame_count)
    return (lo.astype(np.float64) + hi) / 2


def median_integer(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """The median rounded to an integer image, int16: ``⌊(lo + hi + 1) / 2⌋`` (halves round up).

    Snow masks are stored as integers; for odd N this is the exact median.
    """
    return (lo.astype(np.int16) + hi + 1) // 2


# --------------------------------------------------------------------------- internals


class _Work:
    """Reusable scratch for one stack depth N: a comparison mask for one chunk of columns."""

    def __init__(self, n: int, columns: int):
        self.n = n
        self.k = (n - 1) // 2
        self.chunk = max(1, min(1 << 16, max(64, _CACHE_BYTES // n), columns))
        self.mask = np.empty((n, self.chunk), np.bool_)

    @staticmethod
    def bytes_for(n: int, columns: int) -> int:
        """Scratch bytes: the mask plus per-column candidates, trials and counts."""
        chunk = max(1, min(1 << 16, max(64, _CACHE_BYTES // n), columns))
        return (n + 8) * chunk


def _plan(n: int, h: int, row_bytes: int, budget: int) -> tuple[int, _Work]:
    """Rows per band and the scratch, so that band buffer plus scratch fit ``budget``."""
    one_row = n * row_bytes
    cap = h * row_bytes
    if budget < _Work.bytes_for(n, cap) + one_row:  # a tight budget: chunks of at most one row
        cap = row_bytes
    scratch = _Work.bytes_for(n, cap)
    if budget < scratch + one_row:
        raise ValueError(f"memory budget of {budget} bytes is smaller than one row of all {n} frames "
                         f"plus scratch ({one_row + scratch} bytes); raise the budget")
    rows = max(1, min(h, (budget - scratch) // one_row))
    return rows, _Work(n, min(cap, rows * row_bytes))


def _frames_contiguous(stack: np.ndarray) -> bool:
    """True if every frame ``stack[i]`` is one C-contiguous block (frames may be strided)."""
    if stack.flags.c_contiguous:
        return True
    expected = stack.itemsize
    for size, stride in zip(reversed(stack.shape[1:]), reversed(stack.strides[1:])):
        if size != 1 and stride != expected:
            return False
        expected *= size
    return True


def _count_less(x: np.ndarray, value: np.ndarray, work: _Work, out: np.ndarray) -> np.ndarray:
    """``out[j] = #{i : x[i, j] < value[j]}`` for a chunk ``x`` of shape ``(N, B)``."""
    n, b = x.shape
    mask = work.mask[:, :b]
    np.less(x, value, out=mask)
    m8 = mask.view(np.uint8)
    if n <= _GROUP:
        # Same-dtype reduction: no casting buffer, the fast SIMD path (about 4x the uint16 one).
        return np.add.reduce(m8, axis=0, dtype=np.uint8, out=out)
    out[...] = 0
    for g in range(0, n, _GROUP):
        out += np.add.reduce(m8[g:g + _GROUP], axis=0, dtype=np.uint8)
    return out


def _select(flat: np.ndarray, lo_out: np.ndarray, hi_out: np.ndarray, work: _Work) -> None:
    """Radix selection of the k-th and (k+1)-th smallest of each column of ``flat`` ``(N, P)``."""
    n, p = flat.shape
    k = work.k
    even = n % 2 == 0
    count_dtype = np.uint8 if n <= _GROUP else np.uint16
    for a in range(0, p, work.chunk):
        x = flat[:, a:a + work.chunk]
        b = x.shape[1]
        cand = np.zeros(b, np.uint8)
        cnt = np.empty(b, count_dtype)
        for bit in range(7, -1, -1):
            trial = cand | np.uint8(1 << bit)
            _count_less(x, trial, work, cnt)
            # The k-th smallest v is the largest value with #{x < v} <= k: keep the bit if so.
            np.copyto(cand, trial, where=cnt <= k)
        lo_out[a:a + b] = cand
        if not even:
            hi_out[a:a + b] = cand
            continue
        # (k+1)-th smallest: lo itself if more than k+1 values are <= lo, else the smallest
        # value above lo. (x - lo - 1) mod 256 maps values above lo to 0..254-lo and the rest
        # above that, so its minimum plus lo + 1 is the smallest value above lo.
        nxt = cand + np.uint8(1)  # wraps to 0 for lo == 255, where hi == lo (nothing is above)
        _count_less(x, nxt, work, cnt)  # #{x <= lo}, except where lo == 255
        keep = (cnt >= k + 2) | (cand == 255)
        shifted = work.mask[:, :b].view(np.uint8)
        np.subtract(x, nxt, out=shifted)
        above = nxt + shifted.min(axis=0)
        hi_out[a:a + b] = np.where(keep, cand, above)


def _median_bounds_stream(source: FrameSource, budget_bytes: int, progress: Callable[[int], None] | None,
                          frame_count: int | None) -> tuple[np.ndarray, np.ndarray]:
    if frame_count is None:
        # A pass for the depth only (frames are not kept).
        frame_count = sum(1 for _ in source())
    n = int(frame_count)
    if n == 0:
        raise ValueError("the frame source yielded no frames")
    shape = rows = work = lo = hi = buf = None
    r0 = 0
    while shape is None or r0 < shape[0]:
        i = -1
        for i, f in enumerate(source()):
            if shape is None:  # the first frame of the first band pass fixes the plan
                f = np.asarray(f)
                if f.dtype != np.uint8 or f.ndim < 1:
                    raise ValueError(f"frames must be uint8 (H, ...) arrays, got {f.dtype} {f.shape}")
                shape = f.shape
                rows, work = _plan(n, shape[0], math.prod(shape[1:]), budget_bytes)
                lo = np.empty(shape, np.uint8)
                hi = np.empty(shape, np.uint8)
                buf = np.empty((n, rows) + tuple(shape[1:]), np.uint8)
            if i >= n:
                raise ValueError(f"the frame source yielded more than {n} frames")
            if np.shape(f) != shape:
                raise ValueError(f"frame {i} has shape {np.shape(f)}, earlier frames {shape}")
            r1 = min(shape[0], r0 + rows)
            buf[i, : r1 - r0] = f[r0:r1]
        if shape is None:
            raise ValueError("the frame source yielded no frames")
        if i + 1 != n:
            raise ValueError(f"the frame source yielded {i + 1} frames, expected {n}")
        r1 = min(shape[0], r0 + rows)
        band = buf[:, : r1 - r0]
        _select(band.reshape(n, -1), lo[r0:r1].reshape(-1), hi[r0:r1].reshape(-1), work)
        if progress is not None:
            progress(r1 - r0)
        r0 = r1
    return lo, hi
