"""Benchmark: the exact temporal median of 301 frames of 550×600×3 (the paper's patch).

Peers, on the same input in the same run:
  * numpy.median(stack, axis=0)         the obvious exact median (goal: ours ≥ 5× faster)
  * one plain pass summing the bytes    np.add.reduce(stack, axis=0, dtype=uint32), the memory
                                        floor of anything that reads every value (goal: ≤ 10×)
Also the median of the same patch as a strided view of larger frames (how the masks stage
reads a patch out of a clip): its rows are contiguous, so they are selected as views.

    .venv/bin/python bench/bench_median.py [--frames 301] [--repeats 5]

Timings are medians of several runs, in CPU seconds of this process (all three peers are
single-threaded); these machines are shared, so read the ratios.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from marinesnow.masks.median import median_bounds, median_frame


def timed(fn, repeats: int) -> float:
    """Median CPU seconds of this (single-threaded) process: on a shared machine other jobs
    stretch wall time but not the CPU time a computation needs."""
    ts = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn()
        ts.append(time.process_time() - t0)
    return statistics.median(ts)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=301)
    ap.add_argument("--height", type=int, default=600)
    ap.add_argument("--width", type=int, default=550)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--budget-mb", type=int, default=256, help="memory budget of the banded run")
    a = ap.parse_args()

    rng = np.random.default_rng(0)
    n, h, w = a.frames, a.height, a.width
    # Background plus noise plus sparse bright "snow": realistic value statistics.
    bg = rng.integers(20, 200, (h, w, 3), dtype=np.uint8)
    stack = np.empty((n, h, w, 3), np.uint8)
    for i in range(n):
        f = bg.astype(np.int16) + rng.integers(-3, 4, (h, w, 3), dtype=np.int16)
        snow = rng.random((h, w)) < 0.02
        f[snow] += 120
        stack[i] = np.clip(f, 0, 255)
    big = np.zeros((n, h + 80, w + 130, 3), np.uint8)
    big[:, 40:40 + h, 65:65 + w] = stack
    view = big[:, 40:40 + h, 65:65 + w]
    print(f"stack: {n} frames of {w}x{h}x3 uint8 = {stack.nbytes / 1e6:.0f} MB; "
          f"{a.repeats} runs each (median CPU seconds)")

    ref = np.median(stack, axis=0)
    assert np.array_equal(median_frame(stack), ref), "ours differs from numpy.median"
    assert np.array_equal(median_frame(view, budget_bytes=a.budget_mb << 20), ref)

    t_ours = timed(lambda: median_bounds(stack), a.repeats)
    t_view = timed(lambda: median_bounds(view, budget_bytes=a.budget_mb << 20), a.repeats)
    t_floor = timed(lambda: np.add.reduce(stack, axis=0, dtype=np.uint32), a.repeats)
    t_numpy = timed(lambda: np.median(stack, axis=0), max(1, min(a.repeats, 3)))

    print(f"ours (contiguous stack)        {t_ours:8.3f} s")
    print(f"ours (patch view of larger frames) {t_view:8.3f} s")
    print(f"numpy.median                   {t_numpy:8.3f} s")
    print(f"plain sum pass (memory floor)  {t_floor:8.3f} s")
    print("figure | peer | ratio")
    print(f"median 301x550x600x3: ours {t_ours:.3f} s | numpy.median {t_numpy:.3f} s | "
          f"numpy/ours = {t_numpy / t_ours:.1f}x (goal >= 5x)")
    print(f"median 301x550x600x3: ours {t_ours:.3f} s | plain sum pass {t_floor:.3f} s | "
          f"ours/floor = {t_ours / t_floor:.1f}x (goal <= 10x)")
    print(f"median of a patch view: ours {t_view:.3f} s | numpy.median {t_numpy:.3f} s | "
          f"numpy/ours = {t_numpy / t_view:.1f}x")


if __name__ == "__main__":
    main()
