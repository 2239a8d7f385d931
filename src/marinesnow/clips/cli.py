"""``marinesnow extract`` and ``marinesnow probe``: clips out of recordings, and what a recording holds."""

from __future__ import annotations

import argparse
import json
from fractions import Fraction

from .timecode import format_time, parse_time


def _time(text: str) -> Fraction:
    try:
        return parse_time(text)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _extract(args: argparse.Namespace) -> None:
    from .extract import extract_clip

    meta = extract_clip(args.recording, args.start, args.end, args.out, fps=args.fps,
                        preview=args.preview, progress=not args.quiet)
    print(f"{args.out}: {meta['frame_count']} frames {meta['width']}x{meta['height']} "
          f"[{format_time(args.start)}, {format_time(args.end)}) from {args.recording}")


def _probe(args: argparse.Namespace) -> None:
    from .video import probe

    print(json.dumps(probe(args.recording, args.fps).to_json(), indent=2))


def add_parser(subparsers) -> None:
    """Register ``extract`` and ``probe``."""
    e = subparsers.add_parser("extract", help="cut a clip [start, end) out of a recording, frame-exact and lossless")
    e.add_argument("recording", help="video file, or a folder of frames (needs --fps)")
    e.add_argument("--start", type=_time, required=True, help="HH:MM:SS.mmm or seconds")
    e.add_argument("--end", type=_time, required=True, help="HH:MM:SS.mmm or seconds (exclusive)")
    e.add_argument("--out", required=True, help="output clip (.mkv, FFV1); a sidecar .json is written beside it")
    e.add_argument("--fps", type=float, help="frame rate of a frame folder")
    e.add_argument("--preview", help="also write an H.264 preview to this .mp4")
    e.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    e.set_defaults(func=_extract)

    pr = subparsers.add_parser("probe", help="print duration, fps, frame count, size and codec of a recording")
    pr.add_argument("recording")
    pr.add_argument("--fps", type=float, help="frame rate of a frame folder")
    pr.set_defaults(func=_probe)
