"""The enhancement interface: a method maps a window of ``T`` consecutive frames ``(T, H, W, 3)``
uint8 RGB, centred on the frame being enhanced, to that frame's enhanced ``(H, W, 3)`` uint8
image; :func:`windows` streams a video as such windows, completing the ends by reflection."""

from __future__ import annotations

import collections
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np


@dataclass
class Method:
    """A frame-window → frame function and the window length it needs.

    ``indexed`` methods also take the window's frame indices (``fn(window, indices)``, as
    :func:`windows` gives them with ``indices=True``), so that they can reuse what they computed
    of a frame in an earlier window; called without indices they work window by window.
    """

    name: str
    window: int
    fn: Callable[..., np.ndarray]
    indexed: bool = False

    def __call__(self, window: np.ndarray, indices=None) -> np.ndarray:
        return self.fn(window, indices) if self.indexed else self.fn(window)


def reflect_index(i: int, n: int) -> int:
    """Index ``i`` of a sequence of length ``n``, reflected at the ends (no edge repeat)."""
    if n == 1:
        return 0
    period = 2 * (n - 1)
    i = i % period
    return i if i < n else period - i


def windows(frames: Iterator[np.ndarray], t: int, indices: bool = False) -> Iterator[np.ndarray]:
    """Yield, for every frame of the stream, the ``(t, H, W, 3)`` window centred on it
    (with ``indices``: ``(frame indices, window)`` pairs).

    Holds at most ``t`` frames. The ends are completed by :func:`reflect_index`.
    """
    if t % 2 != 1:
        raise ValueError(f"window length must be odd, got {t}")
    r = t // 2
    buf: collections.OrderedDict[int, np.ndarray] = collections.OrderedDict()
    n = 0
    next_out = 0

    def emit(total: int | None):
        nonlocal next_out
        idx = [reflect_index(next_out + d, total) if total is not None else next_out + d
               for d in range(-r, r + 1)]
        if total is None:
            idx = [abs(j) for j in idx]  # only the start can reflect before the end is known
        win = np.stack([buf[j] for j in idx])
        next_out += 1
        while buf and next(iter(buf)) < next_out - r:
            buf.popitem(last=False)
        return (idx, win) if indices else win

    for frame in frames:
        buf[n] = frame
        n += 1
        while next_out + r < n:
            yield emit(None)
    while next_out < n:
        yield emit(n)
