"""Benchmark the synthetic-footage renderer: frames per second per preset.

For each preset (demo 640x360, paper 2048x1080) it renders a few survey frames with the demo's
light and heavy snow, end to end (scene, snow, camera, both FFV1 encodes), and reports the
median frames per second. The peer is the obvious ray caster: the same heightfield marched
in uniform 2 cm steps over the whole slab, every pixel (what the coarse-to-fine search
replaces), timed on the same frame.

    .venv/bin/python bench/bench_sim.py [--frames 6] [--repeats 3] [--presets demo paper]

Timings on shared machines are noisy: compare the ratios, and the medians of several runs.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from marinesnow.sim import Recording, resolve_spec
from marinesnow.sim import raycast
from marinesnow.sim.output import _bitexact
from marinesnow.video import VideoWriter


def render_fps(spec: dict, frames: int, repeats: int) -> float:
    rec = Recording(resolve_spec(spec))
    rates = []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(repeats):
            t0 = time.perf_counter()
            with _bitexact(VideoWriter(Path(tmp) / f"s{r}.mkv", rec.fps)) as ws, \
                    _bitexact(VideoWriter(Path(tmp) / f"c{r}.mkv", rec.fps)) as wc:
                for fr in rec.frames(0, frames):
                    ws.write(fr.snowy)
                    wc.write(fr.clean)
            rates.append(frames / (time.perf_counter() - t0))
    return statistics.median(rates)


def uniform_march(o, d, tile, t_max, step=0.02):
    """The obvious heightfield caster: uniform steps over the slab for every pixel."""
    rays = raycast._Rays.make(o, *d, tile)
    t0, t1, ok = raycast._slab(rays, t_max)
    out = np.full(rays.n, np.inf, np.float32)
    idx = np.flatnonzero(ok)
    span = (t1[idx] - t0[idx]) * rays.subset(idx).length()
    n = int(np.ceil(span.max() / step))
    raycast._solve(rays, t0[idx], t1[idx], n, out, idx, chunk=8)
    return out.reshape(d[0].shape)


def raycast_times(spec: dict, repeats: int) -> tuple[float, float, float]:
    """Median seconds per frame of our caster and of the uniform march, and their agreement.

    The uniform march is slow: it is timed once, on every k-th row (at most ~30k rays),
    and scaled by k.
    """
    rec = Recording(resolve_spec(spec))
    R, c = rec.poses[0]
    Rf = R.astype(np.float32)
    d = tuple(Rf[i, 0] * rec.ru + Rf[i, 1] * rec.rv + Rf[i, 2] for i in range(3))
    k = max(1, int(np.ceil(d[0].size / 30_000)))
    dk = tuple(np.ascontiguousarray(p[::k]) for p in d)
    ours = []
    for _ in range(repeats):
        t = time.perf_counter()
        a = raycast.heightfield_depth(c, d, rec.tile, rec.max_range, rec.intr.fx)
        ours.append(time.perf_counter() - t)
    t = time.perf_counter()
    b = uniform_march(c, dk, rec.tile, rec.max_range)
    peer = [(time.perf_counter() - t) * k]
    a = a[::k]
    fa, fb = np.isfinite(a), np.isfinite(b)
    agree = float(np.mean(np.abs(np.where(fa, a, 0) - np.where(fb, b, 0)) < 0.01))
    return statistics.median(ours), statistics.median(peer), agree


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--presets", nargs="+", default=["demo", "paper"])
    args = ap.parse_args()
    cv2.setNumThreads(1)  # one render job per core, as the workflow runs them
    lines = []
    for preset in args.presets:
        frames = args.frames if preset == "demo" else max(2, args.frames // 3)
        for label, density in (("light snow", 120), ("heavy snow", 900)):
            spec = {"preset": preset, "duration_s": 10, "start_x_m": 34, "path_seed": 3,
                    "snow": {"density_per_m3": density}}
            fps = render_fps(spec, frames, args.repeats)
            lines.append(f"{preset} survey {label}: {fps:.2f} frames/s (render + 2 FFV1 encodes, median of {args.repeats})")
            print(lines[-1], flush=True)
        ours, peer, agree = raycast_times({"preset": preset, "duration_s": 1, "start_x_m": 34}, args.repeats)
        lines.append(f"{preset} heightfield cast: coarse-to-fine {ours * 1e3:.0f} ms vs uniform 2 cm march "
                     f"{peer * 1e3:.0f} ms: {peer / ours:.1f}x faster ({agree:.1%} of pixels within 1 cm)")
        print(lines[-1], flush=True)
    print("-- figures --")
    for line in lines:
        print(line)


if __name__ == "__main__":
    main()
