"""Seeded vehicle randomisation: lamp layouts and camera altitudes per recording seed."""

from __future__ import annotations

import numpy as np
import pytest

from marinesnow.errors import UserError
from marinesnow.sim import Recording, resolve_spec
from marinesnow.sim.randomise import camera_altitude, lamp_layout

ON = {"lamps": True, "lamp_count": [1, 4], "lamp_box_m": [0.8, 0.4], "lamp_aim_deg": 10.0,
      "lamp_power": [0.5, 1.5], "altitude_range_m": [1.2, 2.6]}
TINY = {"width": 64, "height": 36, "duration_s": 0.1, "max_range_m": 5.0, "start_x_m": 34,
        "snow": {"density_per_m3": 0}}


def _spec(seed: int, **over) -> dict:
    return resolve_spec({**TINY, "randomise": {**ON, "seed": seed, **over}})


def test_same_seed_same_layout_other_seeds_other_layouts():
    a, b = lamp_layout(_spec(3)), lamp_layout(_spec(3))
    assert np.array_equal(a.pos, b.pos) and np.array_equal(a.axis, b.axis) and np.array_equal(a.power, b.power)
    assert camera_altitude(_spec(3)) == camera_altitude(_spec(3))
    layouts = [lamp_layout(_spec(s)) for s in range(8)]
    keys = {(len(x.pos), x.pos.round(4).tobytes(), x.power.round(4).tobytes()) for x in layouts}
    assert len(keys) == 8
    assert len({camera_altitude(_spec(s)) for s in range(8)}) == 8


def test_draws_stay_in_their_configured_ranges():
    lp = resolve_spec({})["lamps"]
    counts, alts = [], []
    for s in range(200):
        spec = _spec(s)
        x = lamp_layout(spec)
        n = len(x.pos)
        counts.append(n)
        assert x.pos.shape == (n, 3) and x.axis.shape == (n, 3) and x.power.shape == (n,)
        assert np.all(np.abs(x.pos[:, 0]) <= 0.4 + 1e-6) and np.all(np.abs(x.pos[:, 1]) <= 0.2 + 1e-6)
        assert np.allclose(x.pos[:, 2], lp["forward_m"])
        assert np.all((x.power >= 0.5 * lp["power"]) & (x.power <= 1.5 * lp["power"]))
        assert np.allclose(np.linalg.norm(x.axis, axis=1), 1, atol=1e-6)
        # aimed within lamp_aim_deg of the pair's aim: tilt down by tilt_down_deg +- 10, toe-out 8 +- 10
        tilt = np.degrees(np.arctan2(x.axis[:, 1], np.hypot(x.axis[:, 0], x.axis[:, 2])))
        assert np.all(np.abs(tilt - lp["tilt_down_deg"]) <= 10 + 0.5)
        toe = np.degrees(np.arctan2(x.axis[:, 0] * np.sign(x.pos[:, 0]), x.axis[:, 2]))
        assert np.all(np.abs(toe - lp["toe_out_deg"]) <= 10 + 0.5)
        alts.append(camera_altitude(spec))
    assert set(counts) == {1, 2, 3, 4}
    assert 1.2 <= min(alts) and max(alts) <= 2.6 and max(alts) - min(alts) > 1.0
    assert {len(lamp_layout(_spec(s, lamp_count=[3, 3])).pos) for s in range(10)} == {3}


def test_off_is_the_configured_pair_and_altitude_whatever_the_seed():
    base = resolve_spec(TINY)
    x = lamp_layout(base)
    lp = base["lamps"]
    assert np.allclose(x.pos, [[-lp["separation_m"] / 2, -lp["above_m"], lp["forward_m"]],
                               [lp["separation_m"] / 2, -lp["above_m"], lp["forward_m"]]])
    assert np.allclose(x.power, lp["power"]) and x.axis[0, 0] < 0 < x.axis[1, 0]
    assert camera_altitude(base) == base["camera"]["altitude_m"]
    # the draws' seed changes nothing while randomisation is off: the same bytes
    other = resolve_spec({**TINY, "randomise": {"seed": 9}})
    f0, f1 = next(Recording(base).frames(0, 1)), next(Recording(other).frames(0, 1))
    assert np.array_equal(f0.clean, f1.clean)


def test_a_drawn_vehicle_renders_its_own_light_and_altitude():
    base = resolve_spec(TINY)
    spec = _spec(5)
    rec = Recording(spec)
    assert rec.poses[0][1][2] == pytest.approx(camera_altitude(spec), abs=0.09)  # the survey heaves 8 cm
    assert not np.isclose(rec.poses[0][1][2], Recording(base).poses[0][1][2])
    lit = next(rec.frames(0, 1)).clean
    assert not np.array_equal(lit, next(Recording(base).frames(0, 1)).clean)
    # the drawn lamps are what lights it: one lamp on the left lights the left of the frame
    # more than one on the right does (toe-out points each away from the camera's axis)
    one = {"lamp_count": [1, 1], "lamp_box_m": [0.8, 0.0], "altitude_range_m": [0.0, 0.0]}
    xs = {s: float(lamp_layout(_spec(s, **one)).pos[0, 0]) for s in range(20)}
    left, right = min(xs, key=xs.get), max(xs, key=xs.get)
    assert xs[left] < -0.2 and xs[right] > 0.2
    ratios = []
    for s in (left, right):
        img = next(Recording(_spec(s, **one)).frames(0, 1)).clean.astype(float).mean(2)
        ratios.append(img[:, :32].mean() / img[:, 32:].mean())
    assert ratios[0] > 1.1 * ratios[1], ratios


def test_bad_ranges_name_the_key():
    with pytest.raises(UserError, match=r"randomise\.lamp_count"):
        resolve_spec({"randomise": {"lamp_count": [4, 1]}}, "r")
    with pytest.raises(UserError, match=r"randomise\.lamp_count"):
        resolve_spec({"randomise": {"lamp_count": [0, 2]}}, "r")
    with pytest.raises(UserError, match=r"randomise\.altitude_range_m"):
        resolve_spec({"randomise": {"altitude_range_m": [0.3, 2.0]}}, "r")
    with pytest.raises(UserError, match=r"randomise\.lamp_power"):
        resolve_spec({"randomise": {"lamp_power": [2.0, 1.0]}}, "r")
