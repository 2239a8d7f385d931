"""Recording specs: every parameter with its default, resolution presets, and validation.

A *spec* is one entry of the config's ``simulate.recordings``. It is resolved as
``DEFAULTS`` <- ``PRESETS[spec['preset']]`` <- the spec itself (nested dicts merge key by key),
then checked: an unknown key or a value out of range is a :class:`UserError` naming it.
The schema (``workflow/schemas/config.schema.yaml``, section ``simulate``) documents the same
keys for users.
"""

from __future__ import annotations

import copy
import math

from ..errors import UserError

DEFAULTS: dict = {
    "preset": "demo",
    "path": "survey",            # survey | hover
    "duration_s": 10.0,
    "fps": 10,
    "width": 640,
    "height": 360,
    "start_x_m": 0.0,            # where along the pipeline the recording starts (the scene region)
    "path_seed": 0,              # the vehicle's wobble
    "depth_every": 10,           # store depth for every n-th frame (0: none)
    "max_range_m": 9.0,          # z-depth beyond which rays count as open water
    "exposure_s": 0.02,          # shutter time (motion blur of the snow)
    "optional": False,           # true: rendered only on request (--only NAME, or a rule asking for it)
    "delivery": {                # video.mp4: the snowy recording as ROV footage is delivered (H.264)
        "crf": 23,               # x264 constant rate factor (quality: lower is better; 23 its default)
        "gop": 25,               # a keyframe every this many frames
    },
    "camera": {
        "hfov_deg": 72.0,
        "altitude_m": 1.7,       # above the mean seabed
        "lateral_m": -1.4,       # offset from the pipeline axis (negative: to its right)
        "heading_deg": 20.0,     # yaw relative to the pipeline direction (positive: towards it)
        "pitch_deg": 36.0,       # down-tilt
        "speed_mps": 0.33,       # survey speed along the pipeline
        "jitter_px": 0.0,        # hover: RMS attitude jitter in pixels
        "wander": {"yaw_deg": 4.0, "pitch_deg": 2.5, "roll_deg": 1.2, "heave_m": 0.08, "sway_m": 0.12,
                   "speed_frac": 0.2},
    },
    "optics": {
        "focus_m": 1.6,          # focus distance
        "aperture_m": 0.012,     # effective aperture diameter (defocus blur of near particles)
        "psf_mrad": 1.2,         # lens blur (angular radius)
    },
    "scene": {
        "seed": 0,
        "seabed": "sand",        # sand | mud | rock | vegetation (SEABEDS: defaults of ripples and rocks)
        "grid_m": 0.02,
        "pipeline": {"radius_m": 0.32, "burial_m": 0.1, "meander_m": 0.5, "meander_period_m": 70.0,
                     "joint_spacing_m": 12.2},
        "cable": {"radius_m": 0.035, "offset_m": 1.4},
        "legs": {"first_x_m": 9.0, "spacing_m": 15.0, "offset_m": 2.9, "radius_m": 0.45, "brace_radius_m": 0.2},
        "ripples": {"wavelength_m": 0.13, "height_m": 0.016},
        "rocks": {"cobbles_per_m2": 2.0, "boulders_per_100m2": 4.0, "life_per_m2": 1.5},
    },
    "water": {
        "type": "coastal",                         # coastal | oceanic | turbid (WATERS: defaults of the rest)
        "attenuation_per_m": [0.6, 0.26, 0.3],   # beam attenuation c (R, G, B), 1/m
        "backscatter_per_m": [0.015, 0.03, 0.03],   # volume scattering coefficient b, 1/m
        "phase_g": 0.8,                            # Henyey-Greenstein asymmetry of the water's scattering
        "ambient": [0.0, 0.0015, 0.002],           # residual daylight (radiance of open water)
    },
    "lamps": {
        "separation_m": 0.5, "above_m": 0.12, "forward_m": 0.1, "toe_out_deg": 8.0, "tilt_down_deg": 4.0,
        "power": 1.0, "spot_deg": 14.0, "beam_deg": 48.0, "spot_fraction": 0.6,
        "colour": [1.0, 0.96, 0.88],
    },
    "randomise": {                       # seeded vehicle randomisation (off: the lamps and altitude above)
        "seed": 0,                       # the draw's own seed
        "lamps": False,                  # true: a random lamp layout instead of the symmetric pair
        "lamp_count": [1, 4],            # lamps on the vehicle: a whole number in this range
        "lamp_box_m": [0.8, 0.4],        # their positions: uniform in this (width, height) box around the camera
        "lamp_aim_deg": 10.0,            # each one's toe-out and tilt off the pair's, uniform within this
        "lamp_power": [0.5, 1.5],        # each one's power: lamps.power times a factor uniform in this range
        "altitude_range_m": [0.0, 0.0],  # [lo, hi] with lo < hi: camera altitude uniform in it (else camera.altitude_m)
    },
    "sensor": {
        "seed": 0,
        "exposure": 1.0,                 # relative to the automatic exposure (grey at 2 m -> mid-grey)
        "white": 3.0,                    # filmic shoulder: scene value that maps to white
        "white_balance": [1.3, 1.0, 1.0],
        "vignetting": 0.55,
        "noise_shot": 0.0004,            # display-domain noise variance per unit signal
        "noise_read": 0.004,             # display-domain noise floor (std)
        "flicker": 0.008,                # relative std of the lamps' exposure flicker
        "flicker_tau_s": 0.6,
        "exposure_drift": 0.04,          # auto-exposure hunting: relative std of the exposure ...
        "exposure_drift_tau_s": 2.0,     # ... swinging back over this time
        "wb_drift": 0.015,               # white balance drift: relative std of the red and blue gains ...
        "wb_drift_tau_s": 5.0,           # ... correlated over this time
        "metering": 0.0,                 # auto-exposure from the scene: 0 off, 1 brings the mean all the way to ...
        "metering_target": 0.15,         # ... this mean exposed green (scene-linear; the demo scenes: 0.12-0.18)
        "readout_s": 0.0,                # rolling shutter: top-to-bottom row readout time (0: global shutter)
    },
    "snow": {
        "seed": 1,
        "density_per_m3": 20.0,          # particles (of any size in range) per cubic metre
        "size_min_mm": 0.4,
        "size_max_mm": 15.0,
        "size_slope": 2.7,               # n(d) ~ d^-slope
        "albedo_median": 0.6,
        "albedo_sigma": 0.4,             # log-normal spread of particle albedo
        "current_mps": [0.03, 0.012, 0.0],
        "sink_mps": 0.002,
        "turbulence_mps": 0.012,
        "turbulence_tau_s": 1.5,
        "class_edges_mm": [1.2, 4.0],    # size classes (upper diameters) ...
        "box_m": [4.0, 7.0, 10.0],       # ... and the side of each class's cube around the camera
        "near_m": 0.08,                  # nothing closer (the port)
        "visible_threshold": 0.012,      # display contrast (0-1) from which a particle counts as visible
        "rim": 0.15,                     # bokeh rim brightening of defocused discs
        "haze_m2": 4e-5,                 # scattering (1/m) of the snow's unresolved fine material per particle/m^3
        "shape": {                       # outlines and translucency of the particles
            "aspect_sigma": 0.35,        # flocs: length/width = exp(|N(0, sigma)|)
            "fibre_fraction": 0.06,      # a few fibres and chains ...
            "fibre_aspect": 6.0,         # ... up to this many times longer than wide
            "lumpiness": 0.25,           # irregular outline (2nd and 3rd harmonics of the edge)
            "opacity_min": 0.4,          # translucency: opacity uniform in [opacity_min, 1]
        },
        "gusts": {                       # density changing over seconds (0, 0: steady snow)
            "seed": 0,                   # the gusts' own seed (the weather; snow.seed draws the particles)
            "log_std": 0.35,             # log-normal spread of the density over time
            "tau_s": 3.0,                # correlation time of the gusts
            "patchiness": 0.25,          # log-normal spread of the density in space ...
            "patch_m": 2.0,              # ... correlated over this distance (patches drift with the water)
        },
    },
}

PRESETS: dict = {
    "demo": {"width": 640, "height": 360, "fps": 10},
    "paper": {"width": 2048, "height": 1080, "fps": 25},
}

# Kinds of water and seabed: the defaults they give (a spec's own keys still win). Waters per
# channel (R, G, B): clear oceanic water absorbs red and little else (blue cast, long range);
# coastal water's phytoplankton and dissolved matter take blue too (green cast); turbid water's
# sediment scatters strongly and takes blue most (brown, short range).
WATERS: dict = {
    "coastal": {"attenuation_per_m": [0.6, 0.26, 0.3], "backscatter_per_m": [0.015, 0.03, 0.03],
                "ambient": [0.0, 0.0015, 0.002]},
    "oceanic": {"attenuation_per_m": [0.52, 0.12, 0.08], "backscatter_per_m": [0.004, 0.008, 0.011],
                "ambient": [0.0, 0.0008, 0.0025]},
    "turbid": {"attenuation_per_m": [0.7, 0.5, 0.75], "backscatter_per_m": [0.022, 0.02, 0.014],
               "ambient": [0.0012, 0.001, 0.0004]},
}
SEABEDS: dict = {
    "sand": {},
    "mud": {"ripples": {"height_m": 0.003}, "rocks": {"cobbles_per_m2": 0.3, "boulders_per_100m2": 1.0,
                                                       "life_per_m2": 0.6}},
    "rock": {"ripples": {"height_m": 0.0}, "rocks": {"cobbles_per_m2": 9.0, "boulders_per_100m2": 14.0,
                                                      "life_per_m2": 2.5}},
    "vegetation": {"ripples": {"height_m": 0.006}, "rocks": {"cobbles_per_m2": 1.0, "life_per_m2": 1.0}},
}

_CHOICES = {"path": ("survey", "hover"), "preset": tuple(PRESETS), "water.type": tuple(WATERS),
            "scene.seabed": tuple(SEABEDS)}
_POSITIVE = {"delivery.gop", "duration_s", "fps", "width", "height", "max_range_m", "exposure_s", "camera.hfov_deg",
             "camera.altitude_m", "optics.focus_m", "scene.grid_m", "snow.size_min_mm", "snow.size_max_mm",
             "snow.turbulence_tau_s", "sensor.white", "sensor.flicker_tau_s", "snow.gusts.tau_s", "snow.gusts.patch_m",
             "sensor.exposure_drift_tau_s", "sensor.wb_drift_tau_s", "sensor.metering_target",
             "scene.pipeline.radius_m", "scene.cable.radius_m", "scene.legs.radius_m", "scene.ripples.wavelength_m"}


# Offsets and angles that may be negative (everything else may not).
_SIGNED = {"start_x_m", "camera.lateral_m", "camera.heading_deg", "camera.pitch_deg", "lamps.above_m",
           "lamps.forward_m", "lamps.toe_out_deg", "lamps.tilt_down_deg", "scene.cable.offset_m",
           "scene.legs.first_x_m", "scene.legs.offset_m"}


def _merge(base: dict, over: dict, where: str, strict: bool = True) -> dict:
    out = copy.deepcopy(base)
    for k, v in over.items():
        key = f"{where}.{k}" if where else k
        if k not in base:
            if strict:
                raise UserError(key, f"unknown key (allowed: {', '.join(base)})")
            out[k] = copy.deepcopy(v)
        elif isinstance(base[k], dict):
            if not isinstance(v, dict):
                raise UserError(key, "must be a mapping")
            out[k] = _merge(base[k], v, key, strict)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _walk(d: dict, prefix: str = ""):
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            yield from _walk(v, key + ".")
        else:
            yield key, v


def resolve_spec(spec: dict, where: str = "simulate.recordings") -> dict:
    """The full spec: defaults, then the preset, then ``spec``; validated (UserError)."""
    if not isinstance(spec, dict):
        raise UserError(where, "must be a mapping of parameters")
    preset = spec.get("preset", DEFAULTS["preset"])
    if preset not in PRESETS:
        raise UserError(f"{where}.preset", f"unknown preset {preset!r} (choose {', '.join(PRESETS)})")
    full = _merge(DEFAULTS, PRESETS[preset], "")
    # the kinds of water and seabed give defaults, below the spec's own keys
    for section, key, table in (("water", "type", WATERS), ("scene", "seabed", SEABEDS)):
        given = spec.get(section)
        kind = given.get(key, full[section][key]) if isinstance(given, dict) else full[section][key]
        if kind not in table:
            raise UserError(f"{where}.{section}.{key}", f"must be one of {', '.join(table)}, got {kind!r}")
        full = _merge(full, {section: table[kind]}, "")
    full = _merge(full, spec, where)
    ref = dict(_walk(DEFAULTS))
    for key, v in _walk(full):
        name = f"{where}.{key}"
        default = ref[key]
        if key in _CHOICES:
            if v not in _CHOICES[key]:
                raise UserError(name, f"must be one of {', '.join(_CHOICES[key])}, got {v!r}")
            continue
        if isinstance(default, bool):
            if not isinstance(v, bool):
                raise UserError(name, f"must be true or false, got {v!r}")
        elif isinstance(default, list):
            if not (isinstance(v, list) and len(v) == len(default)
                    and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)):
                raise UserError(name, f"must be a list of {len(default)} numbers, got {v!r}")
            if key != "snow.current_mps" and min(v) < 0:
                raise UserError(name, f"must not hold negative numbers, got {v!r}")
        elif isinstance(default, (int, float)):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise UserError(name, f"must be a number, got {v!r}")
            if isinstance(default, int) and not isinstance(default, bool) and key.endswith(("seed", "width", "height", "every")) \
                    and v != int(v):
                raise UserError(name, f"must be a whole number, got {v!r}")
            if key in _POSITIVE and v <= 0:
                raise UserError(name, f"must be positive, got {v!r}")
            if v < 0 and key not in _SIGNED:
                raise UserError(name, f"must not be negative, got {v!r}")
    if full["sensor"]["metering"] > 1:
        raise UserError(f"{where}.sensor.metering", f"must be from 0 (off) to 1 (full), got {full['sensor']['metering']!r}")
    if full["snow"]["size_min_mm"] >= full["snow"]["size_max_mm"]:
        raise UserError(f"{where}.snow.size_min_mm", "must be below snow.size_max_mm")
    if full["width"] < 16 or full["height"] < 16:
        raise UserError(f"{where}.width", "frames must be at least 16x16 pixels")
    rz = full["randomise"]
    for key in ("lamp_count", "lamp_power", "altitude_range_m"):
        if rz[key][0] > rz[key][1]:
            raise UserError(f"{where}.randomise.{key}", f"must be a range [low, high], got {rz[key]!r}")
    if rz["lamp_count"][0] < 1 or any(v != int(v) for v in rz["lamp_count"]):
        raise UserError(f"{where}.randomise.lamp_count", f"must be whole numbers from 1, got {rz['lamp_count']!r}")
    lo, hi = rz["altitude_range_m"]
    altitude = lo if hi > lo else full["camera"]["altitude_m"]
    if altitude <= full["scene"]["pipeline"]["radius_m"] * 2 + 0.3:
        key = "randomise.altitude_range_m" if hi > lo else "camera.altitude_m"
        raise UserError(f"{where}.{key}", "puts the camera into the structures; raise it")
    if full["duration_s"] * full["fps"] < 1:
        raise UserError(f"{where}.duration_s", "gives no frame at this fps")
    return full
