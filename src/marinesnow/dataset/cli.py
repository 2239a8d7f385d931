"""``marinesnow materialize``: the composed pairs of a split as PNG files (for users who want files)."""

from __future__ import annotations

import argparse


def _materialize(args: argparse.Namespace) -> None:
    from ..outputs import check_paths
    from .pairs import materialize

    check_paths([args.summary], [args.out])

    n = materialize(args.summary, args.split, args.out, crop=args.crop, limit=args.limit, root=args.root,
                    progress=not args.quiet)
    print(f"{args.out}: {n} {args.split} pairs (snowy/ and clean/ PNG per sequence, pairs.csv)")


def add_parser(subparsers) -> None:
    """Register ``materialize`` on the CLI's subparsers."""
    p = subparsers.add_parser("materialize", help="write the composed (snowy, clean) pairs of a split as PNG files")
    p.add_argument("--summary", default="results/dataset/summary.json",
                   help="the dataset summary the workflow wrote (default: %(default)s)")
    p.add_argument("--split", choices=["train", "test"], default="test")
    p.add_argument("--out", required=True, help="output folder (must not exist or be empty)")
    p.add_argument("--crop", type=int, help="centre crop side in pixels (default: the whole pair)")
    p.add_argument("--limit", type=int, help="write at most this many pairs")
    p.add_argument("--root", help="folder the summary's paths are relative to (default: the current one)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_materialize)
