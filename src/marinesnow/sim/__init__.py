"""Synthetic underwater footage with marine snow, and its ground truth (the demo's default data).

A physically based CPU renderer (vectorised numpy and OpenCV): a seabed heightfield with
sand ripples, rocks, sea life, a pipeline and a cable, jacket members as cylinders; a pinhole
camera on a survey or hover path; water attenuation and backscatter, vehicle lamps,
vignetting, exposure flicker and sensor noise; and marine snow as a 3-D particle population
with defocus and motion blur. Each snowy recording comes with its clean twin, the camera
poses, the intrinsics, depth and the snow layer's ground truth.

Entry point: :func:`simulate_recording`; the ``simulate`` subcommand is in :mod:`.cli`.
"""

from .output import FILES, simulate_recording
from .presets import DEFAULTS, PRESETS, resolve_spec
from .render import Recording

__all__ = ["DEFAULTS", "FILES", "PRESETS", "Recording", "resolve_spec", "simulate_recording"]
