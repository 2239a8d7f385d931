"""Enhancement speed and memory per method, at 640×360 and 2048×1080, on the CPU.

For each method and resolution a fresh process enhances a generated lossless clip
(textured frames with bright specks) and reports frames/s and its peak RSS; the peak is
measured at two clip lengths to show it does not grow with the number of frames. The peer
is `none` (decode + lossless encode only: the I/O floor). Prints one line per figure last.

    .venv/bin/python bench/bench_enhance.py [--frames 12] [--methods none,median_spatial,...]
        [--checkpoint results/train/model.pt]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

CHILD = r"""
import json, resource, sys, time
from marinesnow.enhance import enhance_sequence
name, spec, src, out = sys.argv[1], json.loads(sys.argv[2]), sys.argv[3], sys.argv[4]
t0 = time.perf_counter()
stats = enhance_sequence(name, spec, src, out, out + ".json", progress=False, stills=0)
print(json.dumps({"fps": stats["fps_processed"], "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def make_clip(path: Path, n: int, w: int, h: int, seed: int = 0) -> Path:
    from marinesnow.video import write_video

    rng = np.random.default_rng(seed)
    base = (rng.random((h // 8 + 1, w // 8 + 1, 3)) * 200).astype(np.float32)
    import cv2
    base = cv2.resize(base, (w, h), interpolation=cv2.INTER_CUBIC)

    def frames():
        for i in range(n):
            f = base + rng.normal(0, 4, base.shape)
            ys, xs = rng.integers(0, h, 300), rng.integers(0, w, 300)
            for y, x in zip(ys, xs):
                cv2.circle(f, (int(x), int(y)), int(rng.integers(1, 4)), (250, 250, 250), -1)
            yield np.clip(f, 0, 255).astype(np.uint8)

    write_video(path, frames(), 10)
    return path


def run(name: str, spec: dict, src: Path, out: Path) -> dict:
    r = subprocess.run([sys.executable, "-c", CHILD, name, json.dumps(spec), str(src), str(out)],
                       capture_output=True, text=True)
    if r.returncode != 0:
        raise SystemExit(f"{name} failed: {r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--methods", default="none,median_spatial,median_adaptive,median_temporal")
    ap.add_argument("--checkpoint", help="also time the model method with this model.pt")
    ap.add_argument("--tile", type=int, default=512)
    args = ap.parse_args()
    specs = {m: {} for m in args.methods.split(",")}
    specs.get("median_spatial", {}).update(k=5)
    specs.get("median_temporal", {}).update(k=3, frames=3)
    if args.checkpoint:
        specs["model"] = {"checkpoint": args.checkpoint, "tile": args.tile, "overlap": 32, "batch": 1}
    lines = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for w, h in [(640, 360), (2048, 1080)]:
            short = make_clip(tmp / f"s{w}.mkv", args.frames, w, h)
            long = make_clip(tmp / f"l{w}.mkv", 2 * args.frames, w, h)
            res = {}
            for name, spec in specs.items():
                a = run(name, spec, short, str(tmp / f"o_{name}_{w}.mkv"))
                b = run(name, spec, long, str(tmp / f"p_{name}_{w}.mkv"))
                res[name] = (a, b)
                print(f"  {name:16s} {w}x{h}: {a['fps']:.2f} frames/s ({args.frames} frames), "
                      f"peak RSS {a['rss_mb']:.0f} MB ({args.frames} frames) / {b['rss_mb']:.0f} MB "
                      f"({2 * args.frames} frames)", flush=True)
            peer = res["none"][0]["fps"] if "none" in res else None
            for name, (a, b) in res.items():
                ratio = f"{a['fps'] / peer:.3f}" if peer else "n/a"
                lines.append(f"{name} {w}x{h}: {a['fps']:.2f} frames/s | none (I/O floor): "
                             f"{peer:.2f} frames/s | ratio {ratio} | peak RSS {a['rss_mb']:.0f} MB -> "
                             f"{b['rss_mb']:.0f} MB at 2x frames")
    print()
    print("\n".join(lines))


if __name__ == "__main__":
    main()
