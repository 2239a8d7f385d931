"""Per-frame work of a metrics job on its threads.

A metrics job has ``metrics.threads`` cores (2 in the demo). pycolmap uses them; the per-frame
loops around it (SIFT detection, PSNR/SSIM, the change outside snow, plane sweeps) ran on one,
although OpenCV, scikit-image's SciPy filters and NumPy release the GIL. :func:`ordered_map`
runs such a loop on the job's threads and gives the results in the input's order, so every
figure is the same as in one thread: only independent, deterministic per-item work goes through
it (RANSAC, which draws from OpenCV's global RNG, stays in the calling thread).

Measured on the demo (640×360, 2 threads, an AMD EPYC VM): SIFT 67–72 → 42 ms a frame (OpenCV's
own threads inside one ``detectAndCompute`` gain far less than a frame per thread), SSIM 130 →
65 ms a frame, bit for bit the same results.
"""

from __future__ import annotations

import contextlib
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ThreadPoolExecutor
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")


def ordered_map(fn: Callable[[T], R], items: Iterable[T], threads: int) -> Iterator[R]:
    """``map(fn, items)`` on ``threads`` threads: results in order, at most ``2 · threads`` items
    in flight (``items`` may be a generator of frames: only a few are held at a time). One
    thread, or fewer than two, is the plain ``map`` in the calling thread. An exception of
    ``fn`` is raised when its item's result is reached."""
    if threads < 2:
        yield from map(fn, items)
        return
    with ThreadPoolExecutor(threads, thread_name_prefix="metrics") as ex:
        pending: deque = deque()
        try:
            for it in items:
                pending.append(ex.submit(fn, it))
                if len(pending) >= 2 * threads:
                    yield pending.popleft().result()
            while pending:
                yield pending.popleft().result()
        finally:
            for f in pending:
                f.cancel()


@contextlib.contextmanager
def opencv_threads(n: int):
    """OpenCV's own thread count set to ``n`` inside the block (restored after): one while
    :func:`ordered_map` runs OpenCV calls on several threads, so they do not oversubscribe the
    job's cores."""
    import cv2  # noqa: PLC0415

    before = cv2.getNumThreads()
    cv2.setNumThreads(n)
    try:
        yield
    finally:
        cv2.setNumThreads(before)
