"""Report section: the SLAM-relevance and ground-truth metrics of every sequence × method.

Reads ``results/metrics/summary.json`` (the table) and the per-pair ``frames.csv`` files
(keypoints and inlier matches over time). Charts are matplotlib figures embedded as PNG.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .enhance import method_order
from .layout import esc, figure_uri, fmt, img, png_data_uri, pyplot, section, smooth, table

#: (column, header, format) of the main table.
COLUMNS = [
    ("keypoints_per_frame", "keypoints / frame", "{:.0f}"),
    ("matches_raw_per_pair", "raw matches / pair", "{:.0f}"),
    ("matches_inlier_per_pair", "inlier matches / pair", "{:.0f}"),
    ("sfm_registered_fraction", "SfM registered", "{:.0%}"),
    ("sfm_points", "SfM points", "{:,.0f}"),
    ("sfm_mean_track_length", "track length", "{:.2f}"),
    ("sfm_reprojection_error_px", "reproj. error (px)", "{:.2f}"),
    ("dense_points", "dense points", "{:,.0f}"),
    ("dense_points_vs_none", "dense vs none", "{:.3f}×"),
]
GT_COLUMNS = [
    ("psnr", "PSNR (dB)", "{:.2f}"),
    ("ssim", "SSIM", "{:.4f}"),
    ("ate_rmse", "ATE RMSE", "{:.4g}"),
    ("ate_unit", "unit", "{}"),
    ("rpe_trans_rmse", "RPE trans.", "{:.4g}"),
    ("rpe_rot_rmse_deg", "RPE rot. (°)", "{:.3f}"),
    ("dense_accuracy_median", "cloud accuracy (median)", "{:.4g}"),
    ("dense_completeness", "completeness", "{:.1%}"),
    ("dense_within_depth_tol", "points within 2% of depth", "{:.1%}"),
]


def _bars(rows: list[dict]) -> str:
    plt = pyplot()
    seqs = sorted({r["sequence"] for r in rows})
    methods = sorted({r["method"] for r in rows}, key=lambda m: (m != "none", m))
    keys = [("dense_points", "dense points"), ("keypoints_per_frame", "keypoints / frame"),
            ("matches_inlier_per_pair", "inlier matches / pair"), ("sfm_registered_fraction", "SfM registered")]
    fig, axes = plt.subplots(1, len(keys), figsize=(4 * len(keys), 3.2), dpi=100)
    width = 0.8 / max(1, len(methods))
    by = {(r["sequence"], r["method"]): r for r in rows}
    for ax, (key, title) in zip(axes, keys):
        for j, m in enumerate(methods):
            vals = [by.get((s, m), {}).get(key) for s in seqs]
            vals = [np.nan if v is None else float(v) for v in vals]
            ax.bar(np.arange(len(seqs)) + (j - (len(methods) - 1) / 2) * width, vals, width, label=m)
        ax.set_xticks(np.arange(len(seqs)), seqs, fontsize=8)
        ax.set_title(title, fontsize=10)
        ax.tick_params(labelsize=8)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return img(figure_uri(fig), "metrics per method", "per sequence and method")


def _per_frame(frames_csvs: list[Path], smoothing: int) -> str:
    """The paper's per-frame figures: keypoints and inlier matches over time, every method on
    one plot per sequence, smoothed by a centred running mean of ``smoothing`` frames."""
    import pandas as pd

    plt = pyplot()
    by_seq: dict[str, list[tuple[str, object]]] = {}
    for f in frames_csvs:
        if f.exists():
            by_seq.setdefault(f.parent.name, []).append((f.parent.parent.name, pd.read_csv(f)))
    out = []
    for seq, items in sorted(by_seq.items()):
        fig, axes = plt.subplots(1, 2, figsize=(10, 2.8), dpi=100)
        for method, df in sorted(items, key=lambda t: (t[0] != "none", t[0])):
            axes[0].plot(df["frame"], smooth(df["keypoints"], smoothing), label=method, lw=1.2)
            axes[1].plot(df["frame"], smooth(df["matches_inlier"], smoothing), label=method, lw=1.2)
        axes[0].set_title(f"{seq}: keypoints per frame", fontsize=10)
        axes[1].set_title(f"{seq}: inlier matches with the previous frame", fontsize=10)
        for ax in axes:
            ax.set_xlabel("frame", fontsize=8)
            ax.tick_params(labelsize=8)
        axes[0].legend(fontsize=7)
        fig.tight_layout()
        out.append(img(figure_uri(fig), f"{seq} per frame",
                       f"running mean over {smoothing} frames" if smoothing > 1 else None))
    return "".join(out)


def read_cloud(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Points ``(N, 3)`` float and colours ``(N, 3)`` uint8 RGB of a PLY file (open3d)."""
    import open3d as o3d

    pcd = o3d.io.read_point_cloud(str(path))
    pts = np.asarray(pcd.points)
    cols = np.asarray(pcd.colors) if pcd.has_colors() else np.full_like(pts, 0.8)
    return pts, np.clip(cols * 255 + 0.5, 0, 255).astype(np.uint8)


def render_cloud(points: np.ndarray, colors: np.ndarray, size: tuple[int, int] = (360, 240)) -> np.ndarray:
    """A map view of a cloud: orthographic along its least-spread principal axis (the seabed's
    normal), framed on the 1st-99th percentiles, nearer points painted over farther ones."""
    w, h = size
    image = np.full((h, w, 3), 24, np.uint8)
    if len(points) < 3:
        return image
    centred = points - np.median(points, axis=0)
    sample = centred[:: max(1, len(centred) // 20000)]
    axes = np.linalg.svd(sample, full_matrices=False)[2]
    axes *= np.sign(axes[np.arange(3), np.abs(axes).argmax(axis=1)])[:, None]  # deterministic signs
    uvw = centred @ axes.T
    lo, hi = np.percentile(uvw[:, :2], [1, 99], axis=0)
    scale = 0.92 * min(w / max(hi[0] - lo[0], 1e-12), h / max(hi[1] - lo[1], 1e-12))
    mid = (lo + hi) / 2
    x = np.round((uvw[:, 0] - mid[0]) * scale + w / 2).astype(int)
    y = np.round((uvw[:, 1] - mid[1]) * scale + h / 2).astype(int)
    ok = (x >= 0) & (x < w) & (y >= 0) & (y < h)
    order = np.argsort(uvw[ok, 2], kind="stable")  # later writes win: the largest w on top
    image[y[ok][order], x[ok][order]] = colors[ok][order]
    return image


def _clouds(plys: list[Path], methods: list[str]) -> str:
    by_seq: dict[str, dict[str, Path]] = {}
    for f in plys:
        if f.exists():
            by_seq.setdefault(f.parent.name, {})[f.parent.parent.name] = f
    out = []
    for seq, files in sorted(by_seq.items()):
        order = [m for m in methods if m in files] + sorted(set(files) - set(methods))
        figs = []
        for m in order:
            pts, cols = read_cloud(files[m])
            figs.append(img(png_data_uri(render_cloud(pts, cols)), f"{seq} {m} dense cloud",
                            f"{m} · {len(pts):,} points"))
        out.append(f"<h3>{esc(seq)}: dense point clouds</h3>"
                   f'<div class="grid" style="grid-template-columns:repeat({min(len(figs), 4)},1fr)">'
                   + "".join(figs) + "</div>")
    return "".join(out)


def render(files: list[str], ctx) -> str:
    paths = [Path(f) for f in files]
    summary = next((p for p in paths if p.name == "summary.json"), None)
    if summary is None or not summary.exists():
        return section("SLAM-relevance metrics", '<p class="note">No metrics summary.</p>', "metrics")
    data = json.loads(summary.read_text())
    rows = data.get("rows", [])
    detector = next((r.get("detector") for r in rows if r.get("detector")), "–")
    body = [f'<p class="note">The paper judges an enhancement by what SLAM needs: keypoints per frame '
            f"(fewer means less snow), frame-to-frame matches that survive geometric verification (more "
            f"means steadier tracking) and the points of the dense reconstruction (more means better "
            f"mapping; paper Table I: no enhancement 893,076, BEM 802,084.6, theirs 1,142,521.5). Here: "
            f"keypoints by {esc(detector)}; matches by the ratio test, then MAGSAC++ on the essential "
            f"matrix (intrinsics known) or the fundamental matrix; SfM by pycolmap (sequential matching, "
            f"incremental mapping) on a subsample; dense points from plane-sweep stereo between "
            f"neighbouring SfM frames, fused on a voxel grid (voxel = a fixed fraction of the median depth, "
            f"so the count does not depend on the reconstruction's scale).</p>"]
    body.append(table(["sequence", "method"] + [h for _, h, _ in COLUMNS],
                      [[r["sequence"], r["method"]] + [fmt(r.get(k), f) for k, _, f in COLUMNS] for r in rows],
                      left=2))
    if rows:
        body.append(_bars(rows))
    gt_rows = [r for r in rows if any(r.get(k) is not None for k, _, _ in GT_COLUMNS if k != "ate_unit")]
    if gt_rows:
        body.append("<h3>Against ground truth</h3><p class=\"note\">PSNR/SSIM against the clean twin; ATE "
                    "(RMSE after Sim(3) Umeyama alignment) and RPE of the SfM trajectory against the true "
                    "poses; accuracy and completeness of the dense cloud against the rendered geometry "
                    "(tolerance 2% of the median depth).</p>")
        body.append(table(["sequence", "method"] + [h for _, h, _ in GT_COLUMNS],
                          [[r["sequence"], r["method"]] + [fmt(r.get(k), f) for k, _, f in GT_COLUMNS]
                           for r in gt_rows], left=2))
    frames = [p for p in paths if p.name == "frames.csv"]
    if frames:
        body.append("<h3>Over time</h3>" + _per_frame(frames, int(ctx.options.get("smoothing", 5))))
    plys = [p for p in paths if p.suffix == ".ply"]
    if plys:
        kinds = {m: (spec or {}).get("kind", m)
                 for m, spec in ((ctx.config.get("enhance") or {}).get("methods") or {}).items()}
        methods = method_order(list(dict.fromkeys(r["method"] for r in rows)), kinds)
        body.append('<p class="note">Each method\'s fused dense cloud seen from above (along its '
                    "least-spread axis), in its own SfM frame.</p>" + _clouds(plys, methods))
    times = [(r["sequence"], r["method"], *[fmt(r.get(f"time_{k}_s"), "{:.1f}") for k in
              ("decode", "features", "sfm", "dense", "groundtruth")], fmt(r.get("time_total_s"), "{:.1f}"))
             for r in rows]
    body.append("<h3>Time per metric (s)</h3>" + table(["sequence", "method", "decode", "features", "SfM", "dense",
                                                        "ground truth", "total"], times, left=2))
    return section("SLAM-relevance metrics", "".join(body), "metrics")
