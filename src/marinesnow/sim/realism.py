"""Per-frame statistics of marine snow that work on any footage, and the realism sheet.

:func:`snow_statistics` needs nothing but the frame: particles are the bright, compact blobs
that stand above the local background (the frame's grey opening by a disc several particles
wide: a white top-hat), so the same numbers come out of rendered frames and of a user's real footage. They
are what the realism sheet plots side by side: particles per frame, their size histogram and
their contrast against the local background.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..outputs import atomic_output


def snow_statistics(frame: np.ndarray, threshold: float = 12.0, window: int = 15, min_area: int = 1,
                    max_area: int = 2500) -> dict:
    """Statistics of the bright particles of one RGB (H, W, 3) uint8 frame.

    Luma minus its grey opening by a ``window``-px disc (odd) is the local contrast; the connected
    regions (8-neighbour) where it reaches ``threshold`` grey levels, ``min_area`` to
    ``max_area`` px, are the particles. Returns ``particles`` (count), ``areas`` (n,) px,
    ``contrast`` (n,) grey levels (each one's peak), ``luma`` (the frame's mean) and
    ``rms_contrast`` (std of the local contrast over the frame).
    """
    gray = cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2GRAY)
    window = int(window) | 1
    # The local background: a grey opening (the brightest surface that a disc of the window's
    # size fits under). Unlike a median it keeps the edges of large bright things (a pipe, a
    # boulder) and removes only what is smaller than the disc: a white top-hat.
    disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (window, window))
    bg = cv2.morphologyEx(gray, cv2.MORPH_OPEN, disc)
    resid = gray.astype(np.int16) - bg.astype(np.int16)
    mask = (resid >= threshold).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA]
    peak = np.zeros(n, np.int16)
    np.maximum.at(peak, labels.ravel(), resid.ravel())
    keep = (areas >= min_area) & (areas <= max_area)
    return {"particles": int(keep.sum()), "areas": areas[keep].astype(np.int64),
            "contrast": peak[1:][keep].astype(np.float64), "luma": float(gray.mean()),
            "rms_contrast": float(resid.std())}


def footage_statistics(frames, **kw) -> dict:
    """:func:`snow_statistics` of every frame of an iterable: ``particles`` (n,) per frame and
    the pooled ``areas`` and ``contrast`` of all their particles."""
    counts, areas, contrast, luma = [], [], [], []
    for f in frames:
        s = snow_statistics(f, **kw)
        counts.append(s["particles"])
        areas.append(s["areas"])
        contrast.append(s["contrast"])
        luma.append(s["luma"])
    return {"particles": np.asarray(counts), "areas": _cat(areas), "contrast": _cat(contrast),
            "luma": np.asarray(luma)}


def _cat(xs: list) -> np.ndarray:
    return np.concatenate(xs) if xs else np.zeros(0)


def real_frames(path: str | Path, n: int = 20, width: int = 640) -> list[np.ndarray]:
    """Up to ``n`` consecutive RGB frames from the middle of a folder of images (sorted by
    name) or a video, resized to ``width``."""
    path = Path(path)
    out = []
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png", ".bmp", ".tif"))
        mid = max(0, len(files) // 2 - n // 2)
        for p in files[mid:mid + n]:
            img = cv2.imread(str(p), cv2.IMREAD_COLOR)
            if img is not None:
                out.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB))
    else:
        from ..clips import video

        info = video.probe(path)
        mid = max(0, info.frame_count // 2 - n // 2)
        for i, fr in enumerate(video.read_frames(path)):
            if i >= mid + n:
                break
            if i >= mid:
                out.append(fr.image)
    return [cv2.resize(f, (width, int(round(f.shape[0] * width / f.shape[1]))), interpolation=cv2.INTER_AREA)
            for f in out]


def realism_sheet(rendered: dict, real: dict, out: str | Path, **kw) -> Path:
    """A PNG: one frame of each rendered recording and of each real footage (name -> list of
    RGB frames), then particles per frame, the size histogram and the contrast histogram of
    every one of them (:func:`snow_statistics` with ``kw``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = [(f"{k} (rendered)", v) for k, v in rendered.items()] + [(f"{k} (real)", v) for k, v in real.items()]
    stats = {name: footage_statistics(frames, **kw) for name, frames in groups}
    cols = max(3, len(groups))
    fig = plt.figure(figsize=(max(2.6 * cols, 12), 6.6), dpi=100, layout="constrained")
    top, bottom = fig.subfigures(2, 1, height_ratios=[1, 1.5])
    for ax, (name, frames) in zip(top.subplots(1, cols, squeeze=False)[0], groups + [None] * (cols - len(groups))):
        ax.axis("off")
        if name is None:
            continue
        ax.imshow(frames[len(frames) // 2])
        ax.set_title(f"{name}\n{stats[name]['particles'].mean():.0f} blobs/frame", fontsize=8)
    a1, a2, a3 = bottom.subplots(1, 3)
    for name, s in stats.items():
        a1.plot(s["particles"], label=name)
    a1.set(xlabel="frame", ylabel="particles", title="particles per frame")
    a1.legend(fontsize=6)
    bins = np.unique(np.geomspace(1, 2500, 25).astype(int))
    for name, s in stats.items():
        h, e = np.histogram(s["areas"], bins=bins)
        a2.loglog(0.5 * (e[1:] + e[:-1]), np.maximum(h / max(len(s["particles"]), 1), 1e-3), ".-", label=name)
    a2.set(xlabel="area (px)", ylabel="particles per frame", title="size histogram")
    for name, s in stats.items():
        a3.hist(s["contrast"], bins=np.arange(0, 130, 4), histtype="step", density=True, label=name)
    a3.set(xlabel="peak contrast (grey levels)", ylabel="density", title="contrast against local background")
    out = Path(out)
    with atomic_output(out) as tmp:
        fig.savefig(tmp, format=out.suffix.lstrip(".") or "png")
    plt.close(fig)
    return out
