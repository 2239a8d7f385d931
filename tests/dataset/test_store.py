"""Frame stores: a clip decoded once into a memory-mappable .npy, bit-exact, atomically."""

from __future__ import annotations

from fractions import Fraction

import numpy as np
import pytest

from marinesnow.clips import video
from marinesnow.dataset.store import build_frame_store, open_store
from marinesnow.errors import UserError


def test_store_is_the_decoded_clip(tmp_path):
    frames = np.random.default_rng(0).integers(0, 256, (7, 18, 26, 3), dtype=np.uint8)
    clip = tmp_path / "c.mkv"
    video.write_video(clip, frames, Fraction(10))
    info = build_frame_store(clip, tmp_path / "c.npy", expected_frames=7)
    arr = open_store(tmp_path / "c.npy", np.uint8)
    assert isinstance(arr, np.memmap) and arr.shape == (7, 18, 26, 3)
    assert np.array_equal(arr, frames)
    assert info["frames"] == 7 and (info["width"], info["height"]) == (26, 18)


def test_store_frame_count_mismatch_leaves_nothing(tmp_path):
    frames = np.zeros((5, 8, 8, 3), np.uint8)
    clip = tmp_path / "c.mkv"
    video.write_video(clip, frames, Fraction(10))
    with pytest.raises(UserError, match="decoded 5 frames, its sidecar lists 6"):
        build_frame_store(clip, tmp_path / "c.npy", expected_frames=6)
    with pytest.raises(UserError, match="more than the 4 frames"):
        build_frame_store(clip, tmp_path / "c.npy", expected_frames=4)
    assert list(tmp_path.iterdir()) == [clip]


def test_open_store_errors(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        open_store(tmp_path / "none.npy")
    np.save(tmp_path / "m.npy", np.zeros((2, 3), np.int16))
    with pytest.raises(UserError, match="holds int16, expected uint8"):
        open_store(tmp_path / "m.npy", np.uint8)
