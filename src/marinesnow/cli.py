"""The ``marinesnow`` command line: one subcommand per pipeline stage.

Each stage's module registers its own subcommand with ``add_parser(subparsers)`` and sets
``func``; errors a user can cause print one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import sys
from fractions import Fraction

from . import __version__, logs
from .errors import UserError, exit_on_user_error
from .timecode import format_time, parse_time


def _time(text: str) -> Fraction:
    try:
        return parse_time(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _extract(args: argparse.Namespace) -> None:
    from .video import extract_clip

    meta = extract_clip(args.recording, args.start, args.end, args.out, fps=args.fps,
                        preview=args.preview, progress=not args.quiet)
    print(f"{args.out}: {meta['frame_count']} frames {meta['width']}x{meta['height']} "
          f"[{format_time(args.start)}, {format_time(args.end)}) from {args.recording}")


def _probe(args: argparse.Namespace) -> None:
    import json

    from .video import probe

    print(json.dumps(probe(args.recording, args.fps).to_json(), indent=2))


def _enhance(args: argparse.Namespace) -> None:
    from pathlib import Path

    from .enhance import enhance_sequence

    spec = {"kind": args.method}
    for item in args.set or []:
        key, _, value = item.partition("=")
        spec[key] = int(value) if value.lstrip("-").isdigit() else value
    if args.command:
        spec["command"] = args.command
    out = Path(args.out)
    stats = enhance_sequence(args.method, spec, args.input, out, out.with_suffix(".json"),
                             checkpoint=args.checkpoint, fps=args.fps, preview=args.preview,
                             stills_dir=out.with_suffix(".stills") if args.stills else None,
                             stills=args.stills, progress=not args.quiet)
    print(f"{out}: {stats['frames']} frames {stats['width']}x{stats['height']} with {args.method} "
          f"at {stats['fps_processed']:.2f} frames/s")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="marinesnow", description="Marine snow removal pipeline: one subcommand per stage.")
    p.add_argument("--version", action="version", version=f"marinesnow {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    e = sub.add_parser("extract", help="cut a clip [start, end) out of a recording, frame-exact and lossless")
    e.add_argument("recording", help="video file, or a folder of frames (needs --fps)")
    e.add_argument("--start", type=_time, required=True, help="HH:MM:SS.mmm or seconds")
    e.add_argument("--end", type=_time, required=True, help="HH:MM:SS.mmm or seconds (exclusive)")
    e.add_argument("--out", required=True, help="output clip (.mkv, FFV1); a sidecar .json is written beside it")
    e.add_argument("--fps", type=float, help="frame rate of a frame folder")
    e.add_argument("--preview", help="also write an H.264 preview to this .mp4")
    e.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    e.set_defaults(func=_extract)

    pr = sub.add_parser("probe", help="print duration, fps, frame count, size and codec of a recording")
    pr.add_argument("recording")
    pr.add_argument("--fps", type=float, help="frame rate of a frame folder")
    pr.set_defaults(func=_probe)

    en = sub.add_parser("enhance", help="enhance a video (clip, recording or frame folder) with one method")
    en.add_argument("input")
    en.add_argument("--out", required=True, help="output video (.mkv, FFV1); stats .json beside it")
    en.add_argument("--method", required=True,
                    choices=["none", "median_spatial", "median_adaptive", "median_temporal", "model", "external"])
    en.add_argument("--set", action="append", metavar="KEY=VALUE",
                    help="method setting, e.g. k=5, max_k=7, frames=3, tile=512, overlap=32")
    en.add_argument("--checkpoint", help="model: the trained model.pt")
    en.add_argument("--command", help="external: command with {input} and {output}")
    en.add_argument("--fps", type=float, help="frame rate of a frame folder")
    en.add_argument("--preview", help="also write an H.264 preview to this .mp4")
    en.add_argument("--stills", type=int, default=0, help="PNG stills to write beside the output")
    en.add_argument("-q", "--quiet", action="store_true")
    en.set_defaults(func=_enhance)

    import importlib

    for name in STAGE_CLIS:
        importlib.import_module(name).add_parser(sub)
    return p


#: Stage modules that register their own subcommands with ``add_parser(subparsers)``.
STAGE_CLIS = ("marinesnow.sim.cli", "marinesnow.dataset_cli", "marinesnow.train", "marinesnow.metrics.cli")


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logs.setup()
    with exit_on_user_error():
        args.func(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
