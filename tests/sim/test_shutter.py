"""Rolling shutter: each row from its own pose; a sideways pan tilts vertical edges."""

from __future__ import annotations

import numpy as np
import pytest

from marinesnow.sim import Recording, resolve_spec
from marinesnow.sim.camera import Intrinsics
from marinesnow.sim.shutter import apply_rolling_shutter, rolling_shutter_maps, row_times


def _edge_column(img: np.ndarray, row: int) -> float:
    """Sub-pixel column where a dark-to-bright step crosses half height in one row."""
    r = img[row].astype(np.float64)
    i = int(np.argmax(r >= 0.5))
    return i - 1 + (0.5 - r[i - 1]) / (r[i] - r[i - 1])


@pytest.mark.parametrize("speed, readout, z", [(0.5, 0.03, 2.0), (1.0, 0.02, 4.0), (-0.4, 0.05, 1.5)])
def test_a_sideways_moving_camera_tilts_a_vertical_edge_by_speed_times_readout(speed, readout, z):
    intr = Intrinsics.from_fov(640, 90, 70.0)
    H, W = intr.height, intr.width
    img = np.zeros((H, W), np.float32)
    img[:, 321:] = 1.0
    img[:, 320] = 0.5  # the edge at column 320 exactly
    depth = np.full((H, W), z, np.float32)
    R = np.eye(3)
    rows = [(R, np.array([speed * t, 0.0, 0.0])) for t in row_times(H, readout)]
    (rs,) = apply_rolling_shutter(rolling_shutter_maps(depth, intr.K, (R, np.zeros(3)), rows), img)
    top, bottom = _edge_column(rs, 0), _edge_column(rs, H - 1)
    # image speed fx * speed / z px/s, over the readout between the first and last rows' times
    expected = -intr.fx * speed / z * readout * (H - 1) / H
    assert bottom - top == pytest.approx(expected, abs=0.05), (top, bottom, expected)
    assert abs(expected) > 2
    mid = _edge_column(rs, H // 2)
    assert mid == pytest.approx(320.0, abs=abs(expected) / (H - 1) + 0.05)  # the middle row at the frame's time


def test_a_static_camera_and_zero_readout_change_nothing():
    intr = Intrinsics.from_fov(40, 30, 70.0)
    rng = np.random.default_rng(0)
    img = rng.uniform(size=(30, 40, 3)).astype(np.float32)
    depth = rng.uniform(0.5, 3, (30, 40)).astype(np.float32)
    R, c = np.eye(3), np.array([1.0, 2.0, 3.0])
    (same,) = apply_rolling_shutter(rolling_shutter_maps(depth, intr.K, (R, c), [(R, c)] * 30), img)
    assert np.allclose(same, img, atol=1e-5)
    spec = {"width": 64, "height": 36, "duration_s": 0.2, "start_x_m": 34, "snow": {"density_per_m3": 300}}
    a = list(Recording(resolve_spec(spec)).frames())
    b = list(Recording(resolve_spec({**spec, "sensor": {"readout_s": 0.0}})).frames())
    assert all(np.array_equal(x.snowy, y.snowy) for x, y in zip(a, b))


def test_a_moving_render_is_skewed_at_the_top_and_bottom_not_in_the_middle():
    spec = {"width": 96, "height": 55, "duration_s": 0.1, "start_x_m": 34, "snow": {"density_per_m3": 0},
            "camera": {"speed_mps": 2.0}}
    a = next(Recording(resolve_spec(spec)).frames(0, 1)).clean.astype(int)
    b = next(Recording(resolve_spec({**spec, "sensor": {"readout_s": 0.03}})).frames(0, 1)).clean.astype(int)
    diff = np.abs(a - b).mean((1, 2))
    assert diff[27] < 0.25 * diff[:5].mean() and diff[27] < 0.25 * diff[-5:].mean(), diff
