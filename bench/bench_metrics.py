"""All metrics of one 100-frame 640x360 sequence: the time of each, against the 90 s budget.

Input (first that exists): ``--video``; the demo's ``resources/demo/eval_heavy/video.mkv``
(rendered by the simulator, with its ground truth beside it); else the metrics' own ray-cast
test scene, rendered once into build/bench/metrics/ (100 frames, snow composited).

Runs :func:`marinesnow.metrics.evaluate.evaluate` ``--repeat`` times on the snowy video and
reports the median time of each metric (decode, keypoints + matches, SfM, dense, ground
truth). Peers: the whole against the issue's 90 s budget; SfM against the same SfM with
COLMAP's bundle-adjustment schedule (global BA at 1.1x growth, up to 100 global / 25 local
iterations) instead of ours (1.5x, 20 / 10). With ``--clean`` (default on when the recording
has a clean twin) the clean twin is measured once too, to show the metrics move the right
way. Prints one line per figure last: figure, peer, ratio.

    .venv/bin/python bench/bench_metrics.py [--video V] [--repeat 3] [--no-peer] [--no-clean]

With ``--peer-rev REV`` it times the whole of :func:`evaluate` instead, this checkout against a
``git worktree`` of ``REV``, alternating the two in fresh processes (the job's 2 threads each,
one side at a time), and prints each stage's median for both sides and their ratio:

    .venv/bin/python bench/bench_metrics.py --peer-rev e28ce9d [--repeat 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import logging
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from marinesnow.metrics import evaluate as ev
from marinesnow.metrics import sfm as sfm_mod

REPO = Path(__file__).resolve().parents[1]
BUDGET_S = 90.0
GT_NAMES = {"clean": "clean.mkv", "poses": "poses.txt", "intrinsics": "intrinsics.json", "depth": "depth.npz"}
KEYS = ["keypoints_per_frame", "matches_raw_per_pair", "matches_inlier_per_pair", "inlier_ratio",
        "sfm_registered_fraction", "sfm_points", "dense_points", "psnr", "ssim", "ate_rmse",
        "dense_within_depth_tol"]


def find_sequence(arg: str | None) -> Path:
    if arg:
        return Path(arg)
    demo = REPO / "resources/demo/eval_heavy/video.mkv"
    if demo.exists():
        return demo
    from marinesnow.metrics import synthetic

    folder = REPO / "build/bench/metrics"
    if not (folder / "video.mkv").exists():
        t = time.perf_counter()
        synthetic.write_recording(folder, 100, 640, 360, fps=10, depth_every=10, supersample=1)
        print(f"rendered the test scene into {folder} in {time.perf_counter() - t:.0f} s")
    return folder / "video.mkv"


CHILD = r"""
import json, sys, tempfile
from marinesnow.metrics import evaluate as ev
video, gt = sys.argv[1], json.loads(sys.argv[2])
with tempfile.TemporaryDirectory() as tmp:
    res = ev.evaluate(video, tmp, ev.MetricsOptions(), gt_files=gt)
print(json.dumps({"timings": res["timings_s"], "keypoints": res["metrics"]["keypoints_per_frame"],
                  "inliers": res["metrics"]["matches_inlier_per_pair"], "ssim": res["metrics"].get("ssim")}))
"""


def against_peer(video: Path, gt: dict, rev: str, repeat: int) -> None:
    """The whole of evaluate(), this checkout against a worktree of ``rev``, alternating."""
    with tempfile.TemporaryDirectory() as tmp:
        peer = Path(tmp) / "peer"
        subprocess.run(["git", "-C", str(REPO), "worktree", "add", "--detach", str(peer), rev], check=True,
                       capture_output=True)
        try:
            sides = {"this": REPO / "src", "peer": peer / "src"}
            runs: dict[str, list[dict]] = {k: [] for k in sides}
            for r in range(repeat):
                for name in (("this", "peer") if r % 2 == 0 else ("peer", "this")):
                    env = dict(os.environ, PYTHONPATH=str(sides[name]))
                    out = subprocess.run([sys.executable, "-c", CHILD, str(video), json.dumps(gt)], env=env,
                                         capture_output=True, text=True, check=True)
                    res = json.loads(out.stdout.strip().splitlines()[-1])
                    runs[name].append(res)
                    print(f"[{r + 1}/{repeat}] {name}: " + ", ".join(f"{k} {v:.1f} s" for k, v in res["timings"].items()))
        finally:
            subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(peer)], capture_output=True)
    print(f"\nthis checkout against {rev}, {video}, median of {repeat}:")
    for k in runs["this"][0]["timings"]:
        a = statistics.median(x["timings"][k] for x in runs["this"])
        b = statistics.median(x["timings"][k] for x in runs["peer"])
        print(f"{k}: this {a:.1f} s | peer {b:.1f} s | {b / a:.2f}x")
    for k in ("keypoints", "inliers", "ssim"):
        print(f"{k}: this {runs['this'][0][k]} | peer {runs['peer'][0][k]}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--video")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-peer", action="store_true", help="skip the SfM peer run")
    ap.add_argument("--no-clean", action="store_true", help="skip measuring the clean twin")
    ap.add_argument("--peer-rev", help="time the whole of evaluate() against a worktree of this revision")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING)
    if args.peer_rev:
        video = find_sequence(args.video)
        gt = {k: str(video.parent / n) for k, n in GT_NAMES.items() if (video.parent / n).exists()}
        return against_peer(video, gt, args.peer_rev, args.repeat)

    video = find_sequence(args.video)
    gt = {k: str(video.parent / n) for k, n in GT_NAMES.items() if (video.parent / n).exists()}
    opts = ev.MetricsOptions()
    print(f"sequence {video} (ground truth: {', '.join(gt) or 'none'}); detector {opts.features.describe()}")
    runs: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeat):
            res = ev.evaluate(video, Path(tmp) / f"run{r}", opts, gt_files=gt)
            for k, v in res["timings_s"].items():
                runs.setdefault(k, []).append(v)
            print(f"  run {r + 1}: " + ", ".join(f"{k} {v:.1f} s" for k, v in res["timings_s"].items()))
        snowy = res["metrics"]
        n = snowy["frames"]
        clean = None
        if gt.get("clean") and not args.no_clean:
            clean = ev.evaluate(gt["clean"], Path(tmp) / "clean", opts, gt_files=gt)["metrics"]
        peer = None
        if not args.no_peer:
            from marinesnow.clips.video import read_video

            images = read_video(video)
            idx = ev._sfm_indices(len(images), opts.sfm_stride, opts.sfm_max_images)
            K = ev.read_intrinsics(gt["intrinsics"], images.shape[2], images.shape[1]) if "intrinsics" in gt else None
            colmap_ba = dataclasses.replace(opts.sfm, ba_global_ratio=1.1, ba_global_max_iterations=100,
                                            ba_local_max_iterations=25)
            t = time.perf_counter()
            rec = sfm_mod.run_sfm(images[idx], idx, colmap_ba, K=K)
            peer = time.perf_counter() - t
            peer_reg = rec.stats["sfm_registered_fraction"]

    med = {k: statistics.median(v) for k, v in runs.items()}
    print()
    if clean is not None:
        print(f"{'metric':26s} {'snowy':>12s} {'clean twin':>12s}")
        for k in KEYS:
            a, b = snowy.get(k), clean.get(k)
            fa = "–" if a is None else f"{a:.4g}"
            fb = "–" if b is None else f"{b:.4g}"
            print(f"{k:26s} {fa:>12s} {fb:>12s}")
        print()
    for k in ("decode", "features", "sfm", "dense", "groundtruth"):
        line = f"{k} ({n} frames): {med[k]:.1f} s"
        if k == "sfm" and peer is not None:
            line += (f" | COLMAP's BA schedule: {peer:.1f} s (registered {peer_reg:.0%} vs "
                     f"{snowy['sfm_registered_fraction']:.0%}) | ratio {med[k] / peer:.2f}")
        else:
            line += f" | share of the budget {med[k] / BUDGET_S:.0%}"
        print(line)
    print(f"all metrics, {n} frames {res['width']}x{res['height']}: {med['total']:.1f} s | budget {BUDGET_S:.0f} s | "
          f"ratio {med['total'] / BUDGET_S:.2f} (goal <= 1)")


if __name__ == "__main__":
    main()
