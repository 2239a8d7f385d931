"""``marinesnow train``: BVI-Mamba on a pair dataset; ``--config`` is read exactly as the workflow
reads it (:meth:`TrainConfig.from_config`), and flags override single keys."""

from __future__ import annotations

import argparse
import os
import sys

#: flag (argparse dest) -> TrainConfig field
_FLAGS = ("preset", "steps", "epochs", "batch_size", "lr", "patch", "val_every", "checkpoint_every", "workers",
          "device", "seed", "gpus", "threads", "scan_backend")


def _cli(args: argparse.Namespace) -> None:
    import subprocess

    from ..config import load_yaml
    from ..outputs import check_paths
    from .config import TrainConfig
    from .ddp import torchrun_command
    from .pipeline import train_from_summary

    check_paths([args.dataset, args.config], [args.out, os.path.join(args.out, "model.pt")])
    doc = load_yaml(args.config) if args.config else {}
    overrides = {k: getattr(args, k) for k in _FLAGS if getattr(args, k) is not None}
    if args.epochs is not None:
        overrides["steps"] = None
    if args.no_amp:
        overrides["amp"] = False
    cfg = TrainConfig.from_config(doc, where=args.config or "train", **overrides)
    if cfg.gpus > 1 and int(os.environ.get("WORLD_SIZE", "1")) == 1:
        raise SystemExit(subprocess.call(torchrun_command(cfg.gpus, sys.argv[1:])))
    resume = True if args.resume else ("auto" if args.resume_auto else False)
    s = train_from_summary(args.dataset, args.out, cfg, resume=resume, progress=not args.quiet)
    if int(os.environ.get("RANK", "0")) == 0:
        gain = s.get("psnr_gain_db")
        print(f"{args.out}/model.pt: {s['steps']} steps in {s['train_seconds']:.0f} s"
              + (f"; test PSNR {s['val_psnr']:.2f} dB vs snowy {s['input_psnr']:.2f} ({gain:+.2f} dB)" if gain is not None
                 else ""))


def add_parser(subparsers) -> None:
    """Register ``marinesnow train``."""
    p = subparsers.add_parser("train", help="train BVI-Mamba on a pair dataset (dataset summary.json)")
    p.add_argument("--dataset", required=True, help="the dataset's summary.json (from the dataset rule)")
    p.add_argument("--out", required=True, help="output folder: model.pt, log.csv, summary.json, checkpoints/")
    p.add_argument("--config", help="a config YAML read as the workflow reads it (train, dataset.augment, seed; "
                                    "missing keys take the schema's defaults); flags override it")
    p.add_argument("--preset", help="model preset: paper or tiny")
    p.add_argument("--steps", type=int)
    p.add_argument("--epochs", type=int)
    p.add_argument("--batch-size", type=int)
    p.add_argument("--lr", type=float)
    p.add_argument("--patch", type=int, help="training crop size in pixels")
    p.add_argument("--val-every", type=int)
    p.add_argument("--checkpoint-every", type=int)
    p.add_argument("--workers", type=int, help="DataLoader worker processes")
    p.add_argument("--device", help="auto, cpu, cuda")
    p.add_argument("--gpus", type=int, help="GPUs (> 1 runs under torchrun with DDP)")
    p.add_argument("--threads", type=int, help="CPU threads for torch")
    p.add_argument("--seed", type=int)
    p.add_argument("--scan-backend", choices=["auto", "chunked", "reference", "mamba_ssm"])
    p.add_argument("--no-amp", action="store_true", help="no mixed precision on CUDA")
    p.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in OUT/checkpoints")
    p.add_argument("--resume-auto", action="store_true",
                   help="resume if OUT/checkpoints holds a checkpoint of this config and dataset, else start afresh")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cli)
