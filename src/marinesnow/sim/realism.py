"""Per-frame statistics of marine snow that work on any footage, and the realism sheet.

:func:`snow_statistics` needs nothing but the frame: particles are the bright, compact blobs
that stand above the local background (the frame's grey opening by a disc several particles
wide: a white top-hat), so the same numbers come out of rendered frames and of a user's real footage. They
are what the realism sheet plots side by side: particles per frame, their size histogram and
their contrast against the local background.

A top-hat cannot tell a mote from a bright shell on the seabed: on a textured bed most of its
blobs are the bed. :func:`moving_snow_statistics` keeps only what moves against the scene: each
frame minus the median of its neighbours (aligned to it first, one homography and then a dense
optical flow, so a moving camera's scene cancels too), dilated by a pixel so that what the alignment leaves of the static texture
does not count. It too needs nothing but the footage.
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


def _blobs(resid: np.ndarray, threshold: float, min_area: int, max_area: int, valid=None):
    """Connected regions (8-neighbour) of ``resid >= threshold``: areas and peak values."""
    mask = (resid >= threshold).astype(np.uint8)
    if valid is not None:
        mask &= valid
    n, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    areas = stats[1:, cv2.CC_STAT_AREA]
    peak = np.zeros(n, np.float64)
    np.maximum.at(peak, labels.ravel(), resid.ravel().astype(np.float64))
    keep = (areas >= min_area) & (areas <= max_area)
    return areas[keep].astype(np.int64), peak[1:][keep]


def _gray(frame: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(np.ascontiguousarray(frame), cv2.COLOR_RGB2GRAY) if frame.ndim == 3 else frame


def align(ref: np.ndarray, img: np.ndarray, features: int = 300, refine: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """``img`` (H, W) uint8 warped onto ``ref`` by one homography (the scene's dominant
    motion: corners tracked by pyramidal Lucas-Kanade, RANSAC; the identity when too few
    corners are found or track, or its corners moved under half a pixel (median): a static
    camera; then ``img`` itself is returned), then with ``refine`` by a dense optical flow
    (DIS), and the (H, W) uint8 mask (1) of the pixels the homography fills. Nearest-pixel
    resampling: interpolation would lower the peaks of thin bright lines (grout, cables) below
    the frame's own, and they would count as moving."""
    H, W = ref.shape
    Hm = np.eye(3)
    shift = 0.0
    pts = cv2.goodFeaturesToTrack(ref, features, 0.01, 6, blockSize=5)
    if pts is not None and len(pts) >= 12:
        nxt, st, _ = cv2.calcOpticalFlowPyrLK(ref, img, pts, None, winSize=(21, 21), maxLevel=3)
        ok = st.ravel() == 1
        if ok.sum() >= 12:
            M, inl = cv2.findHomography(nxt[ok], pts[ok], cv2.RANSAC, 1.5)
            if M is not None and inl is not None and inl.sum() >= 10:
                Hm = M
                good = inl.ravel() == 1
                shift = float(np.median(np.linalg.norm((nxt[ok] - pts[ok])[good].reshape(-1, 2), axis=1)))
    if shift < 0.5:
        return img, np.ones((H, W), np.uint8)  # the scene moved under half a pixel: a static camera
    warped = cv2.warpPerspective(img, Hm, (W, H), flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
    valid = cv2.warpPerspective(np.ones((H, W), np.uint8), Hm, (W, H), flags=cv2.INTER_NEAREST)
    if refine:
        # What one homography leaves (parallax of the pipe and the relief) a dense flow takes
        # up; a particle, absent from the other frame, gets its surroundings' flow and stays.
        flow = cv2.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_FAST).calc(ref, warped, None)
        gx, gy = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
        warped = cv2.remap(warped, gx + flow[..., 0], gy + flow[..., 1], cv2.INTER_NEAREST,
                           borderMode=cv2.BORDER_REPLICATE)
    return warped, cv2.erode(valid, np.ones((5, 5), np.uint8))


def moving_residual(frames: list, k: int, radius: int = 2, aligned: bool = True,
                    slack: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """What moves in frame ``k`` of a list of RGB (H, W, 3) or grey uint8 frames: its luma
    minus the grey dilation (a square of side ``2 slack + 1`` px) of the per-pixel median of
    its ``radius`` neighbours on each side (without frame ``k``; fewer at the ends), each first
    aligned to frame ``k`` (see :func:`align`; ``aligned=False``: as they are, for a static
    camera). ``slack``: how far off (px) the alignment may leave the scene. Returns the residual
    (H, W) int16 grey levels and the (H, W) uint8 mask of the pixels every neighbour covers."""
    ref = _gray(frames[k])
    others = [j for j in range(max(0, k - radius), min(len(frames), k + radius + 1)) if j != k]
    if not others:
        raise ValueError("moving_residual needs at least two frames")
    valid = np.ones(ref.shape, np.uint8)
    stack = []
    for j in others:
        g = _gray(frames[j])
        if aligned:
            g, v = align(ref, g)
            valid &= v
        stack.append(g)
    med = np.median(np.stack(stack), axis=0).astype(np.uint8) if len(stack) > 1 else stack[0]
    # The dilation: a static speck that the alignment leaves a pixel off still lies under
    # the background's own copy of it; a particle, gone from the neighbours, does not.
    bg = cv2.dilate(med, np.ones((2 * slack + 1, 2 * slack + 1), np.uint8))
    return ref.astype(np.int16) - bg.astype(np.int16), valid


def moving_snow_statistics(frames: list, radius: int = 2, threshold: float = 12.0, min_area: int = 1,
                           max_area: int = 2500, aligned: bool = True, slack: int = 1) -> dict:
    """Particles that move against the scene, frame by frame (:func:`moving_residual` and the
    connected regions where it reaches ``threshold`` grey levels, ``min_area`` to ``max_area``
    px, inside the pixels every neighbour covers). Returns ``particles`` (n,) per frame and
    the pooled ``areas`` (px) and ``contrast`` (each one's peak residual, grey levels)."""
    counts, areas, contrast = [], [], []
    for k in range(len(frames)):
        resid, valid = moving_residual(frames, k, radius, aligned, slack)
        a, c = _blobs(resid, threshold, min_area, max_area, valid)
        counts.append(len(a))
        areas.append(a)
        contrast.append(c)
    return {"particles": np.asarray(counts), "areas": _cat(areas), "contrast": _cat(contrast)}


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
    consecutive RGB frames), then of every one of them the moving particles per frame
    (:func:`moving_snow_statistics`), the bright blobs per frame (:func:`snow_statistics`),
    and the moving particles' size and contrast histograms (``kw``: threshold, areas)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = [(f"{k} (rendered)", v) for k, v in rendered.items()] + [(f"{k} (real)", v) for k, v in real.items()]
    stats = {name: footage_statistics(frames, **kw) for name, frames in groups}
    moving = {name: moving_snow_statistics(frames, **kw) for name, frames in groups}
    cols = max(4, len(groups))
    fig = plt.figure(figsize=(max(2.6 * cols, 14), 6.8), dpi=100, layout="constrained")
    top, bottom = fig.subfigures(2, 1, height_ratios=[1, 1.5])
    for ax, (name, frames) in zip(top.subplots(1, cols, squeeze=False)[0], groups + [None] * (cols - len(groups))):
        ax.axis("off")
        if name is None:
            continue
        ax.imshow(frames[len(frames) // 2])
        ax.set_title(f"{name}\n{moving[name]['particles'].mean():.0f} moving / "
                     f"{stats[name]['particles'].mean():.0f} blobs per frame", fontsize=8)
    a0, a1, a2, a3 = bottom.subplots(1, 4)
    for name in stats:
        line, = a0.plot(moving[name]["particles"], label=name)
        a1.plot(stats[name]["particles"], color=line.get_color(), label=name)
    a0.set(xlabel="frame", ylabel="particles", title="moving particles per frame\n(frame - aligned temporal median)")
    a1.set(xlabel="frame", ylabel="blobs", title="bright blobs per frame\n(top-hat: seabed texture counts too)")
    a0.legend(fontsize=6)
    bins = np.unique(np.geomspace(1, 2500, 25).astype(int))
    for name, s in moving.items():
        h, e = np.histogram(s["areas"], bins=bins)
        a2.loglog(0.5 * (e[1:] + e[:-1]), np.maximum(h / max(len(s["particles"]), 1), 1e-3), ".-", label=name)
    a2.set(xlabel="area (px)", ylabel="particles per frame", title="size histogram (moving)")
    for name, s in moving.items():
        a3.hist(s["contrast"], bins=np.arange(0, 130, 4), histtype="step", density=True, label=name)
    a3.set(xlabel="peak contrast (grey levels)", ylabel="density", title="contrast against the scene (moving)")
    out = Path(out)
    with atomic_output(out) as tmp:
        fig.savefig(tmp, format=out.suffix.lstrip(".") or "png")
    plt.close(fig)
    return out
