"""``marinesnow simulate``: render the configured synthetic recordings, or a contact sheet."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from ..errors import UserError

log = logging.getLogger("marinesnow.sim")


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "simulate", help="render the synthetic demo recordings (simulate.recordings of the config)",
        description="Render the recordings of the config's simulate section into {out_dir}/{name}/ "
                    "(video.mkv, video.mp4, clean.mkv, clean.mp4, poses.txt, intrinsics.json, depth.npz, snow.npz, meta.json), "
                    "or, with --preview, a contact sheet of one clean and one snowy frame of each.")
    p.add_argument("--config", default="config/config.yaml", help="config file (default: %(default)s)")
    p.add_argument("--only", action="append", metavar="NAME",
                   help="render only this recording (repeatable; also renders 'optional' ones)")
    p.add_argument("--out", metavar="DIR", help="output folder instead of simulate.out_dir")
    p.add_argument("--preview", metavar="PNG",
                   help="write a contact sheet (clean and snowy frame of each recording) instead of rendering")
    p.add_argument("--real", action="append", metavar="PATH",
                   help="with --preview: also a realism sheet (PNG-stem.realism.png): rendered frames beside these "
                        "real ones (a folder of images or a video; repeatable, e.g. ../shared/data/subvo/images), "
                        "with moving particles (each frame minus the aligned median of its neighbours) and bright blobs "
                        "per frame, size and contrast histograms of both")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=run)
    return p


def _recordings(args) -> tuple[dict, Path]:
    from ..config import load_yaml

    cfg = load_yaml(args.config)
    sim = cfg.get("simulate") or {}
    if not isinstance(sim, dict):
        raise UserError(f"{args.config}: key 'simulate'", "must be a mapping")
    recs = sim.get("recordings") or {}
    if not recs:
        raise UserError(f"{args.config}: key 'simulate.recordings'", "is empty: nothing to render")
    if args.only:
        unknown = [n for n in args.only if n not in recs]
        if unknown:
            raise UserError(f"{args.config}: key 'simulate.recordings'",
                            f"has no {', '.join(map(repr, unknown))} (known: {', '.join(recs)})")
        recs = {n: recs[n] for n in args.only}
    out = Path(args.out or sim.get("out_dir") or "resources/demo")
    return recs, out


def run(args: argparse.Namespace) -> None:
    from ..outputs import check_paths
    from .output import simulate_recording
    from .presets import resolve_spec
    from .preview import contact_sheet

    check_paths([args.config], [args.preview] if args.preview else [args.out])
    recs, out = _recordings(args)
    for name, spec in recs.items():  # check every spec before spending time on any
        resolve_spec(spec, f"{args.config}: simulate.recordings.{name}")
    if args.preview:
        path = contact_sheet(recs, args.preview)
        print(f"{path}: contact sheet of {', '.join(recs)}")
        if args.real:
            from .preview import realism_preview

            sheet = realism_preview(recs, args.real, Path(path).with_suffix(".realism.png"))
            print(f"{sheet}: realism sheet of {', '.join(recs)} beside {', '.join(args.real)}")
        return
    for name, spec in recs.items():
        if spec.get("optional") and not args.only:
            log.info("%s: optional, skipped (render it with --only %s)", name, name)
            continue
        meta = simulate_recording(spec, out / name, name, progress=not args.quiet)
        print(f"{out / name}: {meta['frame_count']} frames {meta['width']}x{meta['height']} @ {meta['fps']:g} fps, "
              f"{meta['visible_particles_mean']:.1f} visible particles per frame")
