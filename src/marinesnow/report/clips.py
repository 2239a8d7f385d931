"""Report section: the clips cut from the recordings (table and frame thumbnails)."""

from __future__ import annotations

import json
from fractions import Fraction
from pathlib import Path

from ..clips.timecode import format_time
from ..clips.video import read_frames
from .layout import esc, img, png_data_uri, section, table

KIND_TITLES = {"clean": "Clean reference clips", "snow": "Snow clips (static background)",
               "eval": "Evaluation sequences"}


def thumbnails(clip: Path, frame_count: int, fps: Fraction, n: int) -> list[tuple[int, object]]:
    """``n`` evenly spaced frames of a clip, read by seeking (clips are intra-only FFV1)."""
    picks = sorted({round(i * (frame_count - 1) / max(1, n - 1)) for i in range(n)})
    out = []
    for k in picks:
        t = Fraction(k) / fps
        frame = next(read_frames(clip, t, t + Fraction(1, 2) / fps), None)
        if frame is not None:
            out.append((k, frame.image))
    return out


def render(files: list[str], ctx) -> str:
    sidecars = [Path(f) for f in files if f.endswith(".json")]
    n = int(ctx.options.get("thumbnails", 4))
    width = int(ctx.options.get("thumbnail_width", 240))
    rows, strips = [], {}
    for sc in sidecars:
        meta = json.loads(sc.read_text())
        kind = sc.parent.name
        cid = sc.stem
        fps = Fraction(meta["fps"])
        rows.append((KIND_TITLES.get(kind, kind).split(" ")[0].lower(), cid, Path(meta["source"]).name,
                     meta["start_hms"], meta["end_hms"], meta["frame_count"], f"{float(fps):g}",
                     f"{meta['width']}×{meta['height']}", meta["source_codec"]))
        t0 = Fraction(str(meta["first_frame_time"]))
        figs = [img(png_data_uri(im, width), f"{cid} frame {k}", f"{cid} · frame {k} · {format_time(t0 + k / fps)}")
                for k, im in thumbnails(sc.with_suffix(".mkv"), meta["frame_count"], fps, n)]
        strips.setdefault(kind, []).append(f'<div class="strip">{"".join(figs)}</div>')
    total = sum(r[5] for r in rows)
    plural = "s" if len(rows) != 1 else ""
    body = [f'<p class="note">{len(rows)} clip{plural}, {total} frames, cut frame-exact from the recordings '
            f"and stored losslessly (FFV1). Times are [start, end): a clip holds the frames with "
            f"start ≤ t &lt; end.</p>",
            table(["kind", "clip", "recording", "start", "end", "frames", "fps", "size", "source codec"],
                  rows, left=3)]
    for kind in ("clean", "snow", "eval"):
        if kind in strips:
            body.append(f"<h3>{esc(KIND_TITLES[kind])}</h3>" + "".join(strips[kind]))
    return section("Clips", "".join(body), "clips")
