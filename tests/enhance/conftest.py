"""Fixtures of the enhancement tests."""

from __future__ import annotations

from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest

from marinesnow.clips import video


@pytest.fixture
def clip(tmp_path) -> Path:
    """Seven random 42x30 frames at 12.5 fps, as a lossless FFV1 file."""
    frames = np.random.default_rng(7).integers(0, 256, (7, 30, 42, 3), dtype=np.uint8)
    path = tmp_path / "in.mkv"
    video.write_video(path, frames, Fraction(25, 2))
    return path
