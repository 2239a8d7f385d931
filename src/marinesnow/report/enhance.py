"""Report section: the enhanced evaluation sequences — speed per method, stills side by side."""

from __future__ import annotations

import json
from pathlib import Path

import cv2

from .layout import esc, img, png_data_uri, section, table


def render(files: list[str], ctx) -> str:
    stats = [json.loads(Path(f).read_text()) | {"_path": f} for f in files if f.endswith(".json")]
    if not stats:
        return section("Enhancement", '<p class="note">No enhanced sequences.</p>', "enhance")
    methods = list(dict.fromkeys(s["method"] for s in stats))
    sequences = list(dict.fromkeys(Path(s["_path"]).stem for s in stats))
    by = {(s["method"], Path(s["_path"]).stem): s for s in stats}
    rows = []
    for m in methods:
        kinds = {by[(m, q)]["kind"] for q in sequences if (m, q) in by}
        fps = [by[(m, q)]["fps_processed"] for q in sequences if (m, q) in by]
        frames = sum(by[(m, q)]["frames"] for q in sequences if (m, q) in by)
        settings = {k: v for k, v in next(by[(m, q)] for q in sequences if (m, q) in by)["settings"].items()
                    if k not in ("kind", "checkpoint")}
        rows.append((m, ", ".join(sorted(kinds)), ", ".join(f"{k}={v}" for k, v in settings.items()) or "—",
                     frames, f"{sum(fps) / len(fps):.2f}"))
    body = ['<p class="note">Every evaluation sequence through every method; the videos are in '
            '<code>results/enhanced/{method}/{sequence}.mkv</code> (lossless) with an H.264 preview.</p>',
            table(["method", "kind", "settings", "frames", "frames/s"], rows, left=3)]
    width = int(ctx.options.get("thumbnail_width", 240))
    for q in sequences:
        figs_by_still: dict[str, list[str]] = {}
        for m in methods:
            s = by.get((m, q))
            if s is None:
                continue
            d = Path(s["_path"]).with_suffix(".stills")
            for png in sorted(d.glob("*.png")) if d.is_dir() else []:
                image = cv2.imread(str(png))[:, :, ::-1]
                figs_by_still.setdefault(png.stem, []).append(
                    img(png_data_uri(image, width), f"{q} {m} {png.stem}", f"{m} · {png.stem.replace('_', ' ')}"))
        if figs_by_still:
            body.append(f"<h3>{esc(q)}</h3>")
            body.extend(f'<div class="strip">{"".join(f)}</div>' for f in figs_by_still.values())
    return section("Enhancement", "".join(body), "enhance")
