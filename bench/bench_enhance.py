"""Enhancement speed and memory per method, at 640×360 and 2048×1080, on the CPU.

For each method and resolution a fresh process enhances a generated lossless clip
(textured frames with bright specks) and reports frames/s (wall clock, and per CPU second of
the process: on a shared machine the second is what one dedicated core would give, with
``--threads 1``) and its peak RSS; the peak is
measured at two clip lengths to show it does not grow with the number of frames. The peer
is `none` (decode + lossless encode only: the I/O floor). Prints one line per figure last.

The model method (BVI-Mamba, tile 384 / overlap 32 as in the demo config) runs on shorter
clips (``--model-frames`` and twice that); its checkpoint is ``--checkpoint``, else
results/train/model.pt, else a freshly initialised ``tiny`` model saved to a temporary
model file (the speed does not depend on the weights; the line says which was used).
``--model-peer`` also times the model without the per-frame feature cache.

    .venv/bin/python bench/bench_enhance.py [--frames 12] [--methods none,median_spatial,...]
        [--model-frames 3] [--checkpoint results/train/model.pt] [--no-model] [--model-peer]
        [--sizes 640x360,2048x1080] [--threads 1]
    .venv/bin/python bench/bench_enhance.py --tiling [--checkpoint M] [--overlaps 32,64,128]

``--tiling`` instead measures, for the model on a 640×360 window, how far its tiled output
(tile ``--tile``) is from its untiled output (max and mean absolute difference, in the model's
[-1, 1] range) and ``tiling.seam_step`` with feathering and with hard cuts between tiles.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

CHILD = r"""
import json, os, resource, sys, time
import cv2, torch
threads = int(os.environ.get("BENCH_THREADS", "1"))
torch.set_num_threads(threads)
cv2.setNumThreads(threads)
from marinesnow.enhance.sequence import enhance_sequence
name, spec, src, out = sys.argv[1], json.loads(sys.argv[2]), sys.argv[3], sys.argv[4]
cpu = lambda: sum(resource.getrusage(resource.RUSAGE_SELF)[:2])
c0 = cpu()
stats = enhance_sequence(name, spec, src, out, out + ".json", progress=False, stills=0)
print(json.dumps({"fps": stats["fps_processed"], "frames": stats["frames"], "cpu_fps": stats["frames"] / (cpu() - c0),
                  "rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def make_clip(path: Path, n: int, w: int, h: int, seed: int = 0) -> Path:
    from marinesnow.clips.video import write_video

    rng = np.random.default_rng(seed)
    base = (rng.random((h // 8 + 1, w // 8 + 1, 3)) * 200).astype(np.float32)
    import cv2
    base = cv2.resize(base, (w, h), interpolation=cv2.INTER_CUBIC)

    def frames():
        for _i in range(n):
            f = base + rng.normal(0, 4, base.shape)
            ys, xs = rng.integers(0, h, 300), rng.integers(0, w, 300)
            for y, x in zip(ys, xs):
                cv2.circle(f, (int(x), int(y)), int(rng.integers(1, 4)), (250, 250, 250), -1)
            yield np.clip(f, 0, 255).astype(np.uint8)

    write_video(path, frames(), 10)
    return path


def run(name: str, spec: dict, src: Path, out: Path, threads: int) -> dict:
    env = {**os.environ, "BENCH_THREADS": str(threads)}
    r = subprocess.run([sys.executable, "-c", CHILD, name, json.dumps(spec), str(src), str(out)],
                       capture_output=True, text=True, env=env)
    if r.returncode != 0:
        raise SystemExit(f"{name} failed: {r.stderr[-2000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def model_checkpoint(arg: str | None, tmp: Path) -> tuple[str, str]:
    """The model file to time and a few words on what it is."""
    if arg:
        return arg, f"checkpoint {arg}"
    default = Path("results/train/model.pt")
    if default.exists():
        return str(default), f"trained checkpoint {default}"
    import torch

    from marinesnow.models.bvimamba import build_model
    from marinesnow.models.checkpoint import save_model

    torch.manual_seed(0)
    path = save_model(build_model("tiny"), tmp / "fresh_tiny.pt")
    return str(path), "freshly initialised tiny preset (no results/train/model.pt)"


def tiling_report(ckpt: str, tile: int, overlaps: list[int]) -> list[str]:
    import torch

    from marinesnow.enhance import tiling
    from marinesnow.models.checkpoint import load_model

    model = load_model(ckpt).eval()
    g = torch.Generator().manual_seed(0)
    base = torch.nn.functional.interpolate(torch.rand(1, 3, 25, 43, generator=g), size=(360, 640), mode="bicubic")[0]
    x = (base + 0.03 * torch.randn(model.num_frames, 3, 360, 640, generator=g)).clamp(0, 1) * 2 - 1
    lines = []
    with torch.inference_mode():
        full = model(x[None])[0]
        for ov in overlaps:
            d = tiling.tiled_apply(model, x, tile, ov, 1) - full
            feathered = tiling.seam_step(d, full, tile, ov)
            hard = tiling.seam_step(tiling.tiled_apply(model, x, tile, ov, 1, feather=False) - full, full, tile, ov)
            lines.append(f"tiled vs untiled 640x360, tile {tile} overlap {ov}: max {d.abs().max():.2e} "
                         f"mean {d.abs().mean():.2e} | seam step {feathered:.3f} | hard cuts: {hard:.3f}")
            print(lines[-1], flush=True)
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=12)
    ap.add_argument("--methods", default="none,median_spatial,median_adaptive,median_temporal")
    ap.add_argument("--model-frames", type=int, default=3, help="frames of the model's shorter clip")
    ap.add_argument("--checkpoint", help="model file to time (default: results/train/model.pt or a fresh tiny)")
    ap.add_argument("--no-model", action="store_true", help="classical methods only")
    ap.add_argument("--model-peer", action="store_true", help="also time the model without its feature cache")
    ap.add_argument("--tile", type=int, default=384)
    ap.add_argument("--overlap", type=int, default=32)
    ap.add_argument("--sizes", default="640x360,2048x1080")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--tiling", action="store_true", help="tiled vs untiled output of the model, and seams")
    ap.add_argument("--overlaps", default="32,64,128")
    args = ap.parse_args()
    if args.tiling:
        import torch

        torch.set_num_threads(args.threads)
        with tempfile.TemporaryDirectory() as tmp:
            ckpt, what = model_checkpoint(args.checkpoint, Path(tmp))
            print(f"model: {what}")
            lines = tiling_report(ckpt, args.tile, [int(v) for v in args.overlaps.split(",")])
        print()
        print("\n".join(lines))
        return
    specs = {m: ({}, args.frames) for m in args.methods.split(",") if m}
    if "median_spatial" in specs:
        specs["median_spatial"][0].update(k=5)
    if "median_temporal" in specs:
        specs["median_temporal"][0].update(k=3, frames=3)
    lines = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        if not args.no_model:
            ckpt, what = model_checkpoint(args.checkpoint, tmp)
            print(f"model: {what}; tile {args.tile}, overlap {args.overlap}, batch 1, {args.threads} thread(s)")
            mspec = {"kind": "model", "checkpoint": ckpt, "tile": args.tile, "overlap": args.overlap, "batch": 1}
            specs["model"] = (mspec, args.model_frames)
            if args.model_peer:
                specs["model_nocache"] = ({**mspec, "cache": False}, args.model_frames)
        for size in args.sizes.split(","):
            w, h = (int(v) for v in size.split("x"))
            clips = {}
            res = {}
            for name, (spec, n) in specs.items():
                for k in (n, 2 * n):
                    if k not in clips:
                        clips[k] = make_clip(tmp / f"c{w}_{k}.mkv", k, w, h)
                a = run(name, spec, clips[n], tmp / f"o_{name}_{w}.mkv", args.threads)
                b = run(name, spec, clips[2 * n], tmp / f"p_{name}_{w}.mkv", args.threads)
                res[name] = (a, b)
                print(f"  {name:16s} {w}x{h}: {a['fps']:.3f} / {b['fps']:.3f} frames/s "
                      f"({a['cpu_fps']:.3f} / {b['cpu_fps']:.3f} per CPU s), peak RSS "
                      f"{a['rss_mb']:.0f} MB ({a['frames']} frames) / {b['rss_mb']:.0f} MB ({b['frames']} frames)",
                      flush=True)
            peer = res["none"][1]["cpu_fps"] if "none" in res else None
            for name, (a, b) in res.items():
                fps = b["cpu_fps"]  # the longer clip: closer to the steady state
                ratio = f"{fps / peer:.4f}" if peer else "n/a"
                peer_s = f"{peer:.2f}" if peer else "n/a"
                lines.append(f"{name} {w}x{h}: {fps:.3f} frames/CPU-s ({b['fps']:.3f} frames/s wall) | none (I/O "
                             f"floor): {peer_s} frames/CPU-s | ratio {ratio} | peak RSS {a['rss_mb']:.0f} MB "
                             f"({a['frames']} frames) -> {b['rss_mb']:.0f} MB ({b['frames']} frames)")
            if "model" in res and "model_nocache" in res:
                f1, f0 = res["model"][1]["cpu_fps"], res["model_nocache"][1]["cpu_fps"]
                lines.append(f"model {w}x{h} feature cache: {f1:.3f} frames/CPU-s | without: {f0:.3f} | "
                             f"ratio {f1 / f0:.2f}x")
    print()
    print("\n".join(lines))


if __name__ == "__main__":
    main()
