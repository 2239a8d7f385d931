"""Seeded scene randomisation of the vehicle: lamp layouts and camera altitudes.

A recording's ``randomise`` section (see ``presets.DEFAULTS``) draws, from its own ``seed``,
the parts of the vehicle that differ from one survey to the next: how many lamps it carries,
where they sit beside the camera, where they point and how strong each is, and the altitude it
flies at. Off (the default), nothing is drawn and the configured ``lamps`` and
``camera.altitude_m`` are used as they are, so existing recordings render the same bytes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LampLayout:
    """Lamps in the camera frame (OpenCV axes, metres): ``pos`` (n, 3) float32 positions,
    ``axis`` (n, 3) float32 unit beam axes, ``power`` (n,) intensities."""

    pos: np.ndarray
    axis: np.ndarray
    power: np.ndarray

    def to_json(self) -> list:
        return [{"pos_m": [round(float(x), 6) for x in p], "axis": [round(float(x), 6) for x in a],
                 "power": round(float(w), 6)} for p, a, w in zip(self.pos, self.axis, self.power)]


def _axis(toe_rad: float, tilt_rad: float) -> np.ndarray:
    a = np.array([np.sin(toe_rad), np.sin(tilt_rad), np.cos(toe_rad) * np.cos(tilt_rad)])
    return a / np.linalg.norm(a)


def _rng(spec: dict, stream: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([int(spec["randomise"]["seed"]), 0x5CE7E, stream]))


def lamp_layout(spec: dict) -> LampLayout:
    """The recording's lamps: the configured symmetric pair (``lamps``), or, with
    ``randomise.lamps``, ``lamp_count`` lamps (uniform whole number in the range) at random
    places in a ``lamp_box_m`` (width, height) box centred on the camera ``lamps.forward_m``
    ahead, each aimed ``lamp_aim_deg`` at most off the pair's aim (toe-out and tilt, uniform)
    with its own power (``lamps.power`` times a uniform factor in ``lamp_power``)."""
    lp, rz = spec["lamps"], spec["randomise"]
    if not rz["lamps"]:
        sep, up, fwd = lp["separation_m"], lp["above_m"], lp["forward_m"]
        toe, tilt = np.deg2rad(lp["toe_out_deg"]), np.deg2rad(lp["tilt_down_deg"])
        pos = np.array([[-sep / 2, -up, fwd], [sep / 2, -up, fwd]], np.float32)
        axes = []
        for side in (-1, 1):  # exactly the pair's arithmetic before layouts existed: the same bytes
            a = np.array([side * np.sin(toe), np.sin(tilt), np.cos(toe) * np.cos(tilt)])
            axes.append(a / np.linalg.norm(a))
        axis = np.asarray(axes, np.float32)
        return LampLayout(pos, axis, np.full(2, float(lp["power"])))
    rng = _rng(spec, 1)
    lo, hi = (int(round(x)) for x in rz["lamp_count"])
    n = int(rng.integers(lo, hi + 1))
    w, h = rz["lamp_box_m"]
    x = rng.uniform(-w / 2, w / 2, n)
    y = rng.uniform(-h / 2, h / 2, n)
    aim = np.deg2rad(rz["lamp_aim_deg"])
    # toe-out is away from the camera's axis on the lamp's side, as on a real vehicle
    toe = np.sign(x + 1e-12) * np.deg2rad(lp["toe_out_deg"]) + rng.uniform(-aim, aim, n)
    tilt = np.deg2rad(lp["tilt_down_deg"]) + rng.uniform(-aim, aim, n)
    power = float(lp["power"]) * rng.uniform(*rz["lamp_power"], n)
    pos = np.stack([x, y, np.full(n, float(lp["forward_m"]))], 1).astype(np.float32)
    axis = np.asarray([_axis(a, b) for a, b in zip(toe, tilt)], np.float32)
    return LampLayout(pos, axis, power)


def camera_altitude(spec: dict) -> float:
    """The camera's altitude: ``camera.altitude_m``, or with ``randomise.altitude_range_m`` = [lo, hi]
    (lo < hi) one uniform draw from that range."""
    lo, hi = spec["randomise"]["altitude_range_m"]
    if hi <= lo:
        return float(spec["camera"]["altitude_m"])
    return float(_rng(spec, 2).uniform(lo, hi))
