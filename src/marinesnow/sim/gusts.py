"""Snow density that changes over seconds: gusts in time and patches in space.

Real marine snow is not a steady fog: the vehicle passes through clouds of it and the current
brings it in gusts, so the number of particles in view moves by a factor of several within a
minute. Here each particle carries a fixed *presence threshold* ``u`` (uniform on [0, 1]) and a
*patch* value ``p`` (a smooth log-normal field of its position when the population is made,
so patches drift with the water); it is in the water at time ``t`` when

    u * cap < m(t) * p,     m(t) = exp(log_std * x(t) - log_std^2 / 2)

where ``x`` is a stationary Gauss-Markov process (unit variance, correlation time ``tau_s``),
so ``m`` has mean 1 and the configured ``density_per_m3`` stays the mean density. The
population is made ``cap`` times denser than the mean (``cap`` = ``m`` at 2.5 standard
deviations); the rare moments above it are clipped. ``log_std`` 0 gives steady snow.
"""

from __future__ import annotations

import numpy as np

N_WAVES = 6  # plane waves summed into the patch field


def density_cap(g: dict) -> float:
    """How much denser than the mean the population must be made (>= 1)."""
    s = float(g["log_std"])
    ps = float(g["patchiness"])
    # both log-normal factors at 2.5 combined standard deviations, mean-normalised
    tot = np.hypot(s, ps)
    return float(np.exp(2.5 * tot - 0.5 * (s * s + ps * ps))) if tot > 0 else 1.0


def gust_series(g: dict, seed: int, n: int, dt: float) -> np.ndarray:
    """The density factor ``m`` (n,) float64 at ``n`` instants ``dt`` apart (mean 1)."""
    s = float(g["log_std"])
    if s == 0 or n == 0:
        return np.ones(n)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x6057]))
    a = np.exp(-dt / float(g["tau_s"]))
    e = rng.standard_normal(n)
    x = np.empty(n)
    x[0] = e[0]
    for i in range(1, n):
        x[i] = a * x[i - 1] + np.sqrt(1 - a * a) * e[i]
    # A second pass (same correlation) smooths the OU's kinks: gusts swell and fade. Its
    # stationary standard deviation is sqrt(1 + a^2) / (1 + a); scaled back to 1.
    sd = np.sqrt(1 + a * a) / (1 + a)
    y = np.empty(n)
    y[0] = x[0] * sd
    for i in range(1, n):
        y[i] = a * y[i - 1] + (1 - a) * x[i]
    y /= sd
    return np.exp(s * y - 0.5 * s * s)


def patch_values(g: dict, seed: int, pos: np.ndarray) -> np.ndarray:
    """Patch factor (n,) of particles at world positions ``pos`` (3, n): log-normal with
    spread ``patchiness``, correlated over ``patch_m`` (mean 1)."""
    ps = float(g["patchiness"])
    n = pos.shape[1]
    if ps == 0 or n == 0:
        return np.ones(n)
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0x9A7C]))
    k = rng.standard_normal((N_WAVES, 3))
    k *= (2 * np.pi / float(g["patch_m"])) / np.linalg.norm(k, axis=1, keepdims=True)
    phase = rng.uniform(0, 2 * np.pi, N_WAVES)
    f = np.zeros(n)
    for j in range(N_WAVES):
        f += np.cos(k[j, 0] * pos[0] + k[j, 1] * pos[1] + k[j, 2] * pos[2] + phase[j])
    f *= np.sqrt(2.0 / N_WAVES)  # unit variance
    return np.exp(ps * f - 0.5 * ps * ps)
