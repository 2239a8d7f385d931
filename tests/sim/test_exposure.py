"""Auto-exposure metered from the scene: brighter scenes get less exposure."""

from __future__ import annotations

import numpy as np
import pytest

from marinesnow.errors import UserError
from marinesnow.sim import Recording, resolve_spec
from marinesnow.sim.exposure import metered_exposure

HOVER = {"path": "hover", "width": 96, "height": 54, "duration_s": 0.1, "start_x_m": 21, "max_range_m": 6.0,
         "snow": {"density_per_m3": 0},
         "sensor": {"flicker": 0.0, "exposure_drift": 0.0, "wb_drift": 0.0}}


def _frame(metering: float, **camera):
    spec = {**HOVER, "camera": camera, "sensor": {**HOVER["sensor"], "metering": metering}}
    return next(Recording(resolve_spec(spec)).frames(0, 1))


def test_metered_exposure_falls_as_the_scene_brightens():
    vig = np.ones((8, 8, 1), np.float32)
    gains = [metered_exposure(np.full((8, 8, 3), v, np.float32), vig, 1.0, 1.0, 0.3) for v in (0.05, 0.1, 0.3, 0.6)]
    assert np.all(np.diff(gains) < 0) and gains[2] == pytest.approx(1.0)
    assert gains[0] == pytest.approx(6.0) and gains[3] == pytest.approx(0.5)  # (target / mean) ** 1
    assert metered_exposure(np.full((8, 8, 3), 0.6, np.float32), vig, 1.0, 0.5, 0.3) == pytest.approx(0.5 ** 0.5)
    assert metered_exposure(np.full((8, 8, 3), 0.6, np.float32), vig, 1.0, 0.0, 0.3) == 1.0
    assert metered_exposure(np.zeros((8, 8, 3), np.float32), vig, 1.0, 1.0, 0.3) == 16  # bounded


def test_a_close_bright_seabed_darkens_and_open_water_brightens_the_exposure():
    close, far = _frame(1.0, altitude_m=1.0), _frame(1.0, altitude_m=3.5)
    assert close.exposure < 0.8 * far.exposure
    # looking out over the seabed (mostly dark water) brightens it
    down, out = _frame(1.0, pitch_deg=60), _frame(1.0, pitch_deg=8)
    assert out.exposure > 1.2 * down.exposure
    # and it evens out what the frames show, against a fixed exposure that does not react
    fixed = [_frame(0.0, altitude_m=a) for a in (1.0, 3.5)]
    assert fixed[0].exposure == pytest.approx(fixed[1].exposure)
    spread_fixed = abs(fixed[0].clean.mean() - fixed[1].clean.mean())
    assert abs(close.clean.mean() - far.clean.mean()) < 0.6 * spread_fixed


def test_metering_is_checked():
    with pytest.raises(UserError, match=r"sensor\.metering"):
        resolve_spec({"sensor": {"metering": 1.5}}, "r")
