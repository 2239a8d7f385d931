"""Benchmark the synthetic-footage renderer: frames per second per preset, and the demo set.

For each preset (demo 640x360, paper 2048x1080) it renders a few survey frames with the demo's
light and heavy snow, end to end (scene, snow, camera, both FFV1 encodes), and reports the
median frames per second. The peer is the obvious ray caster: the same heightfield marched
in uniform 2 cm steps over the whole slab, every pixel (what the coarse-to-fine search
replaces), timed on the same frame.

Then it renders the whole demo set the way the workflow does (``snakemake -j2``): every
non-optional recording of ``simulate.recordings`` in config/config.yaml, each in a fresh
Python process (``simulate_recording``, as scripts/simulate.py calls it), two at a time,
longest first, and reports the median wall time against the 90 s target (issue 3), with
each recording's wall and CPU seconds and the load average around the runs.

    .venv/bin/python bench/bench_sim.py [--frames 6] [--repeats 3] [--presets demo paper]
                                        [--demo-set-repeats 3] [--jobs 2] [--config config/config.yaml]

Timings on shared machines are noisy: compare the ratios, and the medians of several runs.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import yaml

from marinesnow.clips.video import VideoWriter
from marinesnow.sim import Recording, raycast, resolve_spec

REPO = Path(__file__).resolve().parents[1]
TARGET_S = 90.0  # issue 3: the whole demo set in at most 90 s on the 2-core machine

# One workflow job: render one recording in a fresh interpreter, print its wall and CPU seconds.
JOB = """
import json, sys, time
from marinesnow.sim import simulate_recording
spec, out, name = json.loads(sys.argv[1]), sys.argv[2], sys.argv[3]
t, c = time.perf_counter(), time.process_time()
simulate_recording(spec, out, name)
print(json.dumps({"wall": time.perf_counter() - t, "cpu": time.process_time() - c}))
"""


def render_fps(spec: dict, frames: int, repeats: int) -> tuple[float, float]:
    """Median frames per second by the wall clock and by this process's CPU time (the
    steadier figure on a loaded machine)."""
    rec = Recording(resolve_spec(spec))
    rates, cpu_rates = [], []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(repeats):
            t0, c0 = time.perf_counter(), time.process_time()
            with VideoWriter(Path(tmp) / f"s{r}.mkv", rec.fps) as ws, \
                    VideoWriter(Path(tmp) / f"c{r}.mkv", rec.fps) as wc:
                for fr in rec.frames(0, frames):
                    ws.write(fr.snowy)
                    wc.write(fr.clean)
            rates.append(frames / (time.perf_counter() - t0))
            cpu_rates.append(frames / (time.process_time() - c0))
    return statistics.median(rates), statistics.median(cpu_rates)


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


def demo_set(config: Path, jobs: int) -> tuple[float, dict]:
    """Render every non-optional recording of the config's ``simulate.recordings`` as the
    workflow's jobs do: a fresh process each, ``jobs`` at a time, longest (most frames)
    first. Returns the wall seconds of the whole set and, per recording, its process's
    wall and CPU seconds."""
    cfg = yaml.safe_load(config.read_text())
    recs = {n: s for n, s in (cfg.get("simulate") or {}).get("recordings", {}).items() if not s.get("optional")}
    frames = {}
    for n, s in recs.items():
        full = resolve_spec(s, n)
        frames[n] = int(round(full["duration_s"] * full["fps"]))
    queue = sorted(recs, key=lambda n: -frames[n])
    times = {}
    with tempfile.TemporaryDirectory() as tmp:
        running = {}
        t0 = time.perf_counter()
        while queue or running:
            while queue and len(running) < jobs:
                n = queue.pop(0)
                running[n] = subprocess.Popen([sys.executable, "-c", JOB, json.dumps(recs[n]), str(Path(tmp) / n), n],
                                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)
            time.sleep(0.05)
            for n, proc in list(running.items()):
                if proc.poll() is not None:
                    out, err = proc.communicate()
                    if proc.returncode:
                        raise RuntimeError(f"rendering {n} failed:\n{err}")
                    times[n] = json.loads(out.strip().splitlines()[-1]) | {"frames": frames[n]}
                    del running[n]
        wall = time.perf_counter() - t0
    return wall, times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--presets", nargs="+", default=["demo", "paper"])
    ap.add_argument("--demo-set-repeats", type=int, default=3, help="runs of the whole demo set (0: skip)")
    ap.add_argument("--jobs", type=int, default=2, help="recordings rendered at once (the workflow's -j2)")
    ap.add_argument("--config", type=Path, default=REPO / "config" / "config.yaml")
    args = ap.parse_args()
    cv2.setNumThreads(1)  # one render job per core, as the workflow runs them
    lines = []
    for preset in args.presets:
        frames = args.frames if preset == "demo" else max(2, args.frames // 3)
        for label, density in (("light snow", 120), ("heavy snow", 900)):
            spec = {"preset": preset, "duration_s": 10, "start_x_m": 34, "path_seed": 3,
                    "snow": {"density_per_m3": density}}
            fps, cpu_fps = render_fps(spec, frames, args.repeats)
            lines.append(f"{preset} survey {label}: {fps:.2f} frames/s wall, {cpu_fps:.2f} per CPU second "
                         f"(render + 2 FFV1 encodes, median of {args.repeats}; load {os.getloadavg()[0]:.1f})")
            print(lines[-1], flush=True)
        ours, peer, agree = raycast_times({"preset": preset, "duration_s": 1, "start_x_m": 34}, args.repeats)
        lines.append(f"{preset} heightfield cast: coarse-to-fine {ours * 1e3:.0f} ms vs uniform 2 cm march "
                     f"{peer * 1e3:.0f} ms: {peer / ours:.1f}x faster ({agree:.1%} of pixels within 1 cm)")
        print(lines[-1], flush=True)
    walls = []
    for r in range(args.demo_set_repeats):
        load0 = os.getloadavg()[0]
        wall, times = demo_set(args.config, args.jobs)
        load1 = os.getloadavg()[0]
        walls.append(wall)
        per = ", ".join(f"{n} {t['frames']} frames {t['wall']:.1f} s ({t['cpu']:.1f} s CPU)" for n, t in times.items())
        print(f"demo set run {r + 1}: {wall:.1f} s wall, {sum(t['cpu'] for t in times.values()):.1f} s CPU in all; "
              f"load average {load0:.1f} -> {load1:.1f} on {os.cpu_count()} cores; {per}", flush=True)
    if walls:
        med = statistics.median(walls)
        lines.append(f"demo set ({args.jobs} jobs, longest first): {med:.1f} s wall (median of {len(walls)}: "
                     f"{', '.join(f'{w:.1f}' for w in walls)}) vs target {TARGET_S:.0f} s: "
                     f"{TARGET_S / med:.2f}x {'within' if med <= TARGET_S else 'OVER'} the target")
        print(lines[-1], flush=True)
    print("-- figures --")
    for line in lines:
        print(line)


if __name__ == "__main__":
    main()
