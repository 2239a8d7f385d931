"""``marinesnow masks``: the static patches, temporal medians and snow masks of one snow clip,
exactly as the workflow's ``masks`` rule makes them."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..errors import UserError
from ..outputs import check_paths


def _patches(text: str | None):
    if text is None or text == "auto":
        return "auto"
    boxes = []
    for part in text.split(";"):
        try:
            box = [int(v) for v in part.split(",")]
        except ValueError:
            box = []
        if len(box) != 4:
            raise UserError(f"--patches {text}", "expected 'auto' or boxes 'x,y,w,h;x,y,w,h'")
        boxes.append(box)
    return boxes


def _masks(args: argparse.Namespace) -> None:
    from ..config import load_yaml
    from .snow import MaskSettings, build_masks

    clip = Path(args.clip)
    sidecar = Path(args.sidecar) if args.sidecar else clip.with_suffix(".json")
    if not sidecar.is_file():
        raise UserError(sidecar, "does not exist (the clip's sidecar, as `marinesnow extract` writes it)")
    section = (load_yaml(args.config).get("masks") if args.config else None) or {}
    out = Path(args.out)
    check_paths([clip, sidecar, args.config], [out, out / "masks.npy", out / "info.json", out / "median.npy"])
    info = build_masks(clip, json.loads(sidecar.read_text()), _patches(args.patches),
                       MaskSettings.from_config(section, where=args.config or "masks"),
                       out / "masks.npy", out / "info.json", out / "median.npy", args.id or clip.stem)
    for p in info["patches"]:
        print(f"{out}: {p['id']} {p['box']}: snow {100 * p['stats']['snow_fraction_mean']:.3f}% of pixels")


def add_parser(subparsers) -> None:
    """Register ``masks``."""
    p = subparsers.add_parser("masks", help="static patches, temporal medians and snow masks of a snow clip")
    p.add_argument("clip", help="a lossless clip from `marinesnow extract` (its sidecar .json beside it)")
    p.add_argument("--out", required=True, help="output folder: masks.npy, median.npy, info.json")
    p.add_argument("--patches", help="'auto' (default) or boxes 'x,y,w,h;x,y,w,h' in pixels of the clip")
    p.add_argument("--config", help="a config YAML whose 'masks:' section is used (missing keys: the schema's defaults)")
    p.add_argument("--sidecar", help="the clip's sidecar JSON (default: CLIP with suffix .json)")
    p.add_argument("--id", help="clip id for the mask ids (default: the clip's file stem)")
    p.set_defaults(func=_masks)
