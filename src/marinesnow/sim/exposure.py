"""The camera's exposure over a recording: lamp flicker, auto-exposure hunting, white-balance
drift (seeded series, one value per frame) and the auto-exposure metered from the scene.

``s`` is a resolved spec's ``sensor`` section (``presets.DEFAULTS``).
"""

from __future__ import annotations

import numpy as np


def flicker_series(s: dict, fps: float, n: int) -> np.ndarray:
    """The lamps' flicker (n,): a Gauss-Markov walk of relative std ``flicker`` over ``flicker_tau_s``."""
    rng = np.random.default_rng(np.random.SeedSequence([int(s["seed"]), 0xF11C]))
    a = np.exp(-1.0 / (fps * s["flicker_tau_s"]))
    x = np.zeros(n)
    v = rng.standard_normal()
    for i in range(n):
        x[i] = v
        v = a * v + np.sqrt(1 - a * a) * rng.standard_normal()
    return (1 + s["flicker"] * x).astype(np.float32)


def exposure_hunting(s: dict, fps: float, n: int) -> np.ndarray:
    """The camera's auto-exposure hunting (n,): a damped oscillation driven by noise (an
    AR(2) process in log exposure: it overshoots and swings back over ~``tau``), relative
    std ``exposure_drift``; the same in both frames (the camera meters the scene)."""
    amp = float(s["exposure_drift"])
    if amp == 0:
        return np.ones(n, np.float32)
    rng = np.random.default_rng(np.random.SeedSequence([int(s["seed"]), 0xAE]))
    r = np.exp(-1.0 / (fps * s["exposure_drift_tau_s"]))
    w = 2 * np.pi / (fps * 2 * s["exposure_drift_tau_s"])  # swings with period 2 tau
    a1, a2 = 2 * r * np.cos(w), -r * r
    x = np.zeros(n + 50)
    e = rng.standard_normal(n + 50)
    for i in range(2, n + 50):
        x[i] = a1 * x[i - 1] + a2 * x[i - 2] + e[i]
    x = x[50:]  # a burn-in: roughly stationary from the first frame
    x /= np.sqrt((1 - a2) / ((1 + a2) * ((1 - a2) ** 2 - a1 * a1)))  # the AR(2)'s stationary std
    return np.exp(amp * x).astype(np.float32)


def wb_drift_series(s: dict, fps: float, n: int) -> np.ndarray:
    """The camera's white balance drifting (n, 3) (red and blue gains relative to green,
    each a slow Gauss-Markov walk of relative std ``wb_drift`` over ``wb_drift_tau_s``)."""
    out = np.ones((n, 3), np.float32)
    if float(s["wb_drift"]) == 0:
        return out
    rng = np.random.default_rng(np.random.SeedSequence([int(s["seed"]), 0x3B]))
    a = np.exp(-1.0 / (fps * s["wb_drift_tau_s"]))
    v = rng.standard_normal(2)
    for i in range(n):
        out[i, 0], out[i, 2] = np.exp(float(s["wb_drift"]) * v)
        v = a * v + np.sqrt(1 - a * a) * rng.standard_normal(2)
    return out


def metered_exposure(L: np.ndarray, vignette: np.ndarray, gain: float, strength: float, target: float,
                     step: int = 4) -> float:
    """The auto-exposure's correction (a factor on ``gain``) for scene radiance ``L`` (H, W, 3)
    float32 seen through ``vignette`` (H, W, 1): the mean exposed green (every ``step``-th
    pixel; the vignetting weights the centre, as a camera's centre-weighted meter does) is
    brought towards ``target`` by ``(target / mean) ** strength`` (0: none, 1: all the way),
    within a factor of 16 either way. A bright close seabed gives < 1, dark open water > 1.
    The camera meters the frame it exposes (a real one the frames before: one frame's lag at
    10 fps; this way every frame stays a function of its index alone); the damped hunting
    (``exposure_drift``) comes on top."""
    m = float((L[::step, ::step, 1] * vignette[::step, ::step, 0]).mean()) * gain
    return float(np.clip((target / max(m, 1e-9)) ** strength, 1 / 16, 16))
