"""``marinesnow enhance``: one video through one method; ``--set KEY=VALUE`` settings are checked
by the same schema as the config's ``enhance.methods`` (:func:`.registry.method_settings`)."""

from __future__ import annotations

import argparse
from pathlib import Path

import yaml

from ..errors import UserError


def parse_settings(items: list[str] | None) -> dict:
    """``["k=5", "cache=false"]`` -> ``{"k": 5, "cache": False}`` (values read as YAML scalars)."""
    out = {}
    for item in items or []:
        key, eq, value = item.partition("=")
        if not eq or not key:
            raise UserError(f"--set {item}", "expected KEY=VALUE")
        try:
            out[key] = yaml.safe_load(value) if value else ""
        except yaml.YAMLError:
            out[key] = value
    return out


def _enhance(args: argparse.Namespace) -> None:
    from .registry import method_settings
    from .sequence import enhance_sequence

    spec = {"kind": args.method, **parse_settings(args.set)}
    if args.command:
        spec["command"] = args.command
    if args.checkpoint:
        spec["checkpoint"] = args.checkpoint
    from .keep import parse_box

    spec = method_settings(args.method, spec, where="--set")
    keep = [parse_box(b) for b in args.keep or []]
    out = Path(args.out)
    stats = enhance_sequence(args.method, spec, args.input, out, out.with_suffix(".json"), fps=args.fps,
                             preview=args.preview, stills_dir=out.with_suffix(".stills") if args.stills else None,
                             stills=args.stills, progress=not args.quiet, keep=keep, keep_where="--keep")
    print(f"{out}: {stats['frames']} frames {stats['width']}x{stats['height']} with {args.method} "
          f"at {stats['fps_processed']:.2f} frames/s")


def add_parser(subparsers) -> None:
    """Register ``enhance``."""
    from .registry import kinds

    en = subparsers.add_parser("enhance", help="enhance a video (clip, recording or frame folder) with one method")
    en.add_argument("input")
    en.add_argument("--out", required=True, help="output video (.mkv, FFV1); stats .json beside it")
    en.add_argument("--method", required=True, choices=kinds())
    en.add_argument("--set", action="append", metavar="KEY=VALUE",
                    help="method setting, e.g. k=5, max_k=7, frames=3, tile=448, overlap=192 "
                         "(every key and default: $defs.methods in workflow/schemas/config.schema.yaml)")
    en.add_argument("--checkpoint", help="model: the trained model.pt (default: the shipped weights, "
                                         "resources/weights/tiny.pt)")
    en.add_argument("--command", help="external: command with {input} and {output}")
    en.add_argument("--keep", action="append", metavar="X,Y,W,H",
                    help="a box (pixels) the output takes unchanged from the input, e.g. a burnt-in "
                         "timestamp or depth readout; repeat for several")
    en.add_argument("--fps", type=float, help="frame rate of a frame folder")
    en.add_argument("--preview", help="also write an H.264 preview to this .mp4")
    en.add_argument("--stills", type=int, default=0, help="PNG stills to write beside the output")
    en.add_argument("-q", "--quiet", action="store_true")
    en.set_defaults(func=_enhance)
