"""The exact temporal median: equal to numpy.median (odd/even N, ties, strided input, streamed
input), within a memory budget smaller than the stack."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from marinesnow.masks.median import median_bounds, median_frame, median_integer


def _stack(rng, n, shape, levels=256):
    x = rng.integers(0, levels, (n, *shape), dtype=np.uint8)
    return x if levels == 256 else (x * (255 // (levels - 1))).astype(np.uint8)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 9, 10, 254, 255, 256, 257, 300, 301, 600])
def test_equals_numpy_median(n):
    rng = np.random.default_rng(n)
    x = _stack(rng, n, (6, 5, 3))
    assert np.array_equal(median_frame(x), np.median(x, axis=0))
    # many ties: only 4 distinct levels
    y = _stack(rng, n, (6, 5, 3), levels=4)
    assert np.array_equal(median_frame(y), np.median(y, axis=0))


@pytest.mark.parametrize("n", [31, 32])
def test_extreme_values(n):
    x = np.zeros((n, 2, 3), np.uint8)
    x[:, 0] = 255
    x[: n // 2, 1, 0] = 255  # half the frames at 255: even N gives 127.5
    x[: n // 2 + 1, 1, 1] = 255
    assert np.array_equal(median_frame(x), np.median(x, axis=0))


@pytest.mark.parametrize("n", [41, 40])
def test_under_budget_in_bands(n):
    """Strided views of a stack, with a budget of a third of them."""
    rng = np.random.default_rng(7)
    full = _stack(rng, n, (64, 760, 3))
    view = full[:, 2:62, 20:740:2]  # rows not contiguous: copied band by band
    bands = []
    got = median_frame(view, budget_bytes=view.nbytes // 3, progress=bands.append)
    assert np.array_equal(got, np.median(view, axis=0))
    assert len(bands) > 3 and sum(bands) == view.shape[1]
    patch = full[:, 2:62, 10:370]  # a patch: contiguous rows, selected as views (no copies)
    bands = []
    assert np.array_equal(median_frame(patch, budget_bytes=view.nbytes // 3, progress=bands.append),
                          np.median(patch, axis=0))
    assert sum(bands) == patch.shape[1]


@pytest.mark.parametrize("n", [63, 64])
def test_streamed_source_never_holds_the_stack(n):
    """A source decoded afresh each pass: the peak allocation stays well below N frames."""
    shape = (96, 256, 3)

    def source():
        rng = np.random.default_rng(3)  # same frames on every pass
        for _ in range(n):
            yield rng.integers(0, 256, shape, dtype=np.uint8)

    stack = np.stack(list(source()))
    expected = np.median(stack, axis=0)
    budget = stack.nbytes // 3
    del stack
    tracemalloc.start()
    try:
        bands = []
        got = median_frame(source, budget_bytes=budget, progress=bands.append)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert np.array_equal(got, expected)
    assert len(bands) > 3
    assert peak < budget + 4 * np.prod(shape) * 8, f"peak {peak} bytes, budget {budget}"
    assert np.array_equal(median_frame(source, budget_bytes=budget, frame_count=n), expected)
    with pytest.raises(ValueError, match="expected"):
        median_frame(source, budget_bytes=budget, frame_count=n + 1)
    with pytest.raises(ValueError, match="more than"):
        median_frame(source, budget_bytes=budget, frame_count=n - 1)


def test_tight_budget_one_row_chunks():
    x = _stack(np.random.default_rng(2), 300, (7, 50, 3))
    budget = 300 * 150 + 308 * 150  # one row of all frames plus one row of scratch
    assert np.array_equal(median_frame(x[:, :, :40], budget_bytes=budget), np.median(x[:, :, :40], axis=0))


def test_bounds_and_integer_median():
    x = np.array([[10], [20], [30], [41]], np.uint8)  # even: middle values 20 and 30
    lo, hi = median_bounds(x)
    assert (lo[0], hi[0]) == (20, 30)
    assert median_integer(lo, hi)[0] == 25
    lo, hi = median_bounds(np.array([[10], [21]], np.uint8))
    assert median_integer(lo, hi)[0] == 16 and median_frame(np.array([[10], [21]], np.uint8))[0] == 15.5


def test_bad_input():
    with pytest.raises(ValueError, match="uint8"):
        median_frame(np.zeros((3, 4, 4), np.float32))
    with pytest.raises(ValueError, match="non-empty"):
        median_frame(np.zeros((0, 4, 4), np.uint8))
    with pytest.raises(ValueError, match="budget"):
        median_frame(np.zeros((5, 4, 4), np.uint8)[:, :, ::2], budget_bytes=10)
    with pytest.raises(ValueError, match="no frames"):
        median_frame(lambda: iter(()))


@settings(max_examples=60, deadline=None)
@given(arrays(np.uint8, st.tuples(st.integers(1, 40), st.integers(1, 5), st.integers(1, 5))))
def test_property_equals_numpy(x):
    assert np.array_equal(median_frame(x), np.median(x, axis=0))
    assert np.array_equal(median_frame(x[:, ::-1], budget_bytes=(2 << 20)), np.median(x[:, ::-1], axis=0))
