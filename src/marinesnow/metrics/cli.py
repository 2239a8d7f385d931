"""``marinesnow evaluate``: every metric of one video, with whatever ground truth is given."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "evaluate", help="keypoints, frame-to-frame matches, SfM, dense points (+ PSNR/SSIM, ATE with ground truth)",
        description="Measure a video as the paper does (keypoints per frame, frame-to-frame matches, SfM, "
                    "points of the dense reconstruction) and, where ground truth is given, PSNR/SSIM, ATE/RPE and "
                    "the dense cloud's accuracy. Writes metrics.json, frames.csv, trajectory.txt, dense.ply.")
    p.add_argument("video", help="video file, or a folder of frames (needs --fps)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--clean", help="the clean twin (same frames without snow) for PSNR/SSIM")
    p.add_argument("--poses", help="ground-truth trajectory: TUM poses.txt (metres) or SUBVO gt1.csv (cm)")
    p.add_argument("--intrinsics", help="intrinsics.json (fx, fy, cx, cy, width, height); else SfM estimates them")
    p.add_argument("--depth", help="depth.npz (true z-depth maps with their frame indices)")
    p.add_argument("--fps", type=float, help="frame rate of a frame folder")
    p.add_argument("--first-frame", type=int, default=0,
                   help="recording frame index of the video's first frame (to find it in the ground truth)")
    p.add_argument("--config", help="a config YAML whose 'metrics:' section to use (default: config/config.yaml "
                                    "if present, else the built-in defaults)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> None:
    from ..config import load_yaml
    from ..outputs import check_paths
    from .evaluate import MetricsOptions, evaluate

    inputs = [args.video, args.clean, args.poses, args.intrinsics, args.depth, args.config]
    check_paths(inputs, [args.out] + [Path(args.out) / n for n in ("metrics.json", "frames.csv", "trajectory.txt",
                                                                  "dense.ply")])
    cfg_path = args.config or ("config/config.yaml" if Path("config/config.yaml").exists() else None)
    cfg = load_yaml(cfg_path) if cfg_path else {}
    opts = MetricsOptions.from_config(cfg.get("metrics"), seed=int(cfg.get("seed", 0)), where=cfg_path or "defaults")
    gt = {k: getattr(args, k) for k in ("clean", "poses", "intrinsics", "depth") if getattr(args, k)}
    res = evaluate(args.video, args.out, opts, gt_files=gt, fps=args.fps, first_frame=args.first_frame,
                   labels={"sequence": Path(args.video).stem, "method": "cli"})
    m = res["metrics"]
    keys = ["keypoints_per_frame", "matches_raw_per_pair", "matches_inlier_per_pair", "sfm_registered_fraction",
            "sfm_points", "dense_points", "psnr", "ssim", "ate_rmse", "ate_unit"]
    print(json.dumps({k: m.get(k) for k in keys if k in m}, indent=2))
    print(f"{args.out}: metrics.json, frames.csv, trajectory.txt, dense.ply "
          f"({', '.join(f'{k} {v:.1f} s' for k, v in res['timings_s'].items())})")
