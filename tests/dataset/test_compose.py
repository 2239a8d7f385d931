"""Composition: the paper's equation pixel-exactly, mask windows, and plans in bounds for any seed."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from marinesnow.dataset.compose import ClipMeta, add_snow, compose_pair, mask_frame_index, plan_sequence


def test_compose_pair_by_hand():
    # A 4x5 clean frame, one channel repeated; a 2x3 mask at offset (dx, dy) = (1, 2).
    g = np.array([[0, 10, 20, 30, 40],
                  [50, 60, 70, 80, 90],
                  [100, 110, 120, 130, 140],
                  [150, 160, 250, 200, 5]], np.uint8)
    clean = np.repeat(g[:, :, None], 3, axis=2)
    m = np.array([[5, -200, 0],
                  [300, 10, -10]], np.int16)
    mask = np.stack([m, -m, m * 0], axis=2)
    snowy, crop = compose_pair(clean, mask, dx=1, dy=2)
    # crop = [[110, 120, 130], [160, 250, 200]]
    assert crop[..., 0].tolist() == [[110, 120, 130], [160, 250, 200]]
    assert snowy[..., 0].tolist() == [[115, 0, 130], [255, 255, 190]]    # + m, clipped
    assert snowy[..., 1].tolist() == [[105, 255, 130], [0, 240, 210]]    # - m, clipped
    assert snowy[..., 2].tolist() == [[110, 120, 130], [160, 250, 200]]  # + 0
    assert snowy.dtype == np.uint8 and crop.flags.c_contiguous


def test_compose_pair_bounds():
    clean = np.zeros((10, 12, 3), np.uint8)
    mask = np.zeros((4, 5, 3), np.int16)
    compose_pair(clean, mask, 7, 6)  # the far corner fits exactly
    for dx, dy in [(8, 0), (0, 7), (-1, 0)]:
        with pytest.raises(ValueError, match="outside"):
            compose_pair(clean, mask, dx, dy)
    with pytest.raises(ValueError, match="shape"):
        add_snow(clean[:4, :4], mask)


def test_add_snow_matches_int_reference():
    rng = np.random.default_rng(0)
    c = rng.integers(0, 256, (7, 9, 3), dtype=np.uint8)
    m = rng.integers(-300, 300, (7, 9, 3)).astype(np.int16)
    ref = np.clip(c.astype(np.int64) + m, 0, 255).astype(np.uint8)
    assert np.array_equal(add_snow(c, m), ref)
    out = np.empty_like(c)
    add_snow(c, m, out=out)
    assert np.array_equal(out, ref)


def test_mask_frame_index_continuations():
    j = np.arange(12)
    assert mask_frame_index(j, 0, 4, "pingpong").tolist() == [0, 1, 2, 3, 2, 1, 0, 1, 2, 3, 2, 1]
    assert mask_frame_index(j, 2, 4, "pingpong").tolist()[:6] == [2, 3, 2, 1, 0, 1]
    assert mask_frame_index(j, 0, 4, "loop").tolist() == [0, 1, 2, 3] * 3
    assert mask_frame_index(j, 0, 1, "pingpong").tolist() == [0] * 12
    assert mask_frame_index(3, 5, 10, "none") == 8
    with pytest.raises(ValueError, match="beyond"):
        mask_frame_index(j, 0, 4, "none")
    with pytest.raises(ValueError, match="continuation"):
        mask_frame_index(j, 0, 4, "bounce")


def test_plan_needs_something_that_fits():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="no clean clip"):
        plan_sequence(rng, [ClipMeta("c", 5, 100, 100)], [ClipMeta("m", 50, 10, 10)], length=6)
    with pytest.raises(ValueError, match="no clean clip"):
        plan_sequence(rng, [ClipMeta("c", 50, 100, 100)], [ClipMeta("m", 50, 101, 10)], length=6)
    with pytest.raises(ValueError, match="no mask"):
        plan_sequence(rng, [ClipMeta("c", 50, 100, 100)], [ClipMeta("m", 5, 10, 10)], length=6, continuation="none")


def metas(prefix):
    dims = st.tuples(st.integers(1, 400), st.integers(1, 300), st.integers(1, 300))
    return st.lists(dims, min_size=1, max_size=4).map(
        lambda ds: [ClipMeta(f"{prefix}{i}", *d) for i, d in enumerate(ds)])


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**63 - 1), clean=metas("c"), masks=metas("m"), length=st.integers(1, 400),
       continuation=st.sampled_from(["pingpong", "loop", "none"]))
def test_plan_in_bounds_for_any_seed(seed, clean, masks, length, continuation):
    rng = np.random.default_rng(seed)
    try:
        p = plan_sequence(rng, clean, masks, length, continuation)
    except ValueError:
        # Only when truly nothing fits: check that claim against the metadata.
        fits = any(c.frame_count >= length and c.width >= m.width and c.height >= m.height
                   and (continuation != "none" or m.frame_count >= length) for c in clean for m in masks)
        assert not fits
        return
    c = next(c for c in clean if c.id == p.clean_clip)
    m = next(m for m in masks if m.id == p.mask)
    assert (p.width, p.height, p.mask_length, p.length) == (m.width, m.height, m.frame_count, length)
    j = np.arange(length)
    t_clean = p.clean_frames(j)
    t_mask = p.mask_frames(j)
    assert t_clean.min() >= 0 and t_clean.max() < c.frame_count
    assert t_mask.min() >= 0 and t_mask.max() < m.frame_count
    assert 0 <= p.dx <= c.width - m.width and 0 <= p.dy <= c.height - m.height
    if m.frame_count >= length:  # the sliding window fits: no continuation needed
        assert p.mask_start + length <= m.frame_count
        assert np.array_equal(t_mask, p.mask_start + j)
