"""Report section: the enhanced evaluation sequences — speed per method, stills side by side."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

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
    kept = {q: by[(m, q)].get("keep") for m in methods for q in sequences if (m, q) in by and by[(m, q)].get("keep")}
    if kept:
        body.append('<p class="note">Left exactly as recorded by every method (overlay boxes [x, y, w, h], '
                    '<code>enhance.keep</code>): ' + "; ".join(
                        f"{esc(q)}: {esc(', '.join(str(b) for b in boxes))}" for q, boxes in kept.items()) + ".</p>")
    body.append(_stills(sequences, methods, by, ctx))
    return section("Enhancement", "".join(body), "enhance")


def method_order(methods: list[str], kinds: dict[str, str]) -> list[str]:
    """none | ours (learned models) | the other methods, each group in config order."""
    rank = {"none": 0, "model": 1}
    return sorted(methods, key=lambda m: (rank.get(kinds.get(m, m), 2), methods.index(m)))


def draw_features(image: np.ndarray, points: np.ndarray, width: int, radius: int) -> np.ndarray:
    """``image`` resized to ``width`` with a dot at every detected feature."""
    scale = width / image.shape[1]
    small = cv2.resize(image, (width, max(1, round(image.shape[0] * scale))), interpolation=cv2.INTER_AREA)
    if radius > 0:
        for x, y in points * scale:
            cv2.circle(small, (int(round(x)), int(round(y))), radius, (255, 220, 0), -1, cv2.LINE_AA)
    return small


def _stills(sequences: list[str], methods: list[str], by: dict, ctx) -> str:
    """Per sequence a grid: one column per method, one row per still, the features that the
    metrics count (same detector and settings) drawn on each frame."""
    from ..metrics.evaluate import MetricsOptions
    from ..metrics.features import detect, make_detector

    kinds = {m: s["kind"] for (m, _), s in by.items()}
    order = method_order(methods, kinds)
    feats = MetricsOptions.from_config(ctx.config.get("metrics"), where="report").features
    detector, _ = make_detector(feats)
    width = int(ctx.options.get("thumbnail_width", 240))
    radius = int(ctx.options.get("feature_dots", 2))
    out = []
    for q in sequences:
        stills: dict[str, dict[str, Path]] = {}
        for m in order:
            s = by.get((m, q))
            d = Path(s["_path"]).with_suffix(".stills") if s else None
            for png in sorted(d.glob("*.png")) if d is not None and d.is_dir() else []:
                stills.setdefault(png.stem, {})[m] = png
        if not stills:
            continue
        cells = []
        for name, per_method in stills.items():
            for m in order:
                png = per_method.get(m)
                if png is None:
                    cells.append("<figure></figure>")
                    continue
                image = cv2.imread(str(png))[:, :, ::-1]
                pts, _ = detect(image, detector)
                label = f"{m} (ours)" if kinds.get(m) == "model" else m
                cells.append(img(png_data_uri(draw_features(image, pts, 2 * width, radius)),
                                 f"{q} {m} {name}",
                                 f"{label} · {name.replace('_', ' ')} · {len(pts)} keypoints"))
        out.append(f"<h3>{esc(q)}</h3>"
                   f'<div class="grid" style="grid-template-columns:repeat({len(order)},1fr)">'
                   + "".join(cells) + "</div>")
    if out:
        out.insert(0, f'<p class="note">Example frames, one column per method, with the '
                      f"{esc(feats.describe())} keypoints that the metrics count drawn as dots: on "
                      "snowy frames many of them sit on particles.</p>")
    return "".join(out)
