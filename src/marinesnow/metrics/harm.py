"""Harm and the snow/scene split: what a method changed where there is no snow, and which
keypoints and inliers sit on snow rather than on the scene.

The snow region of a frame is the renderer's snow layer where there is one (``snow.npz``
``alpha`` > ``ALPHA_SNOW``), else a detection on the snowy input: pixels more than
``DETECT_LEVELS`` grey levels brighter than their 7×7 median (marine snow is small bright
blobs), grown by ``GROW_PX``. The keypoints and inliers are split on the renderer's region as
it is; the change outside snow is measured outside that region grown by ``GROW_PX`` too, as
the detection is: the delivery codec (H.264) smears each flake a pixel or two beyond its
alpha, and that fringe is the snow's, for a remover to take away.

Off the snow a method should change nothing. The PSNR and the mean colour there see a change
spread over the frame; a few confident blobs on the scene (a highlight on a pole, a burnt-in
timestamp, the grout between tiles darkened as if they were flakes) barely move either, so the
change is also counted per pixel: the share of off-snow pixels changed by more than
``CHANGE_LEVELS`` grey levels in some channel, more than the snow can have put there.

On the snow, where a clean twin exists, :func:`snow_removed` says how much of the snow's light a
method took away (0: none of it, 1: all, down to the clean twin): the SLAM figures move only
when it is large, so it tells a timid remover from one that removes the wrong things.
"""

from __future__ import annotations

import numpy as np

ALPHA_SNOW = 0.02  # the renderer's alpha above which a pixel is snow (as issue 14 splits)
DETECT_LEVELS = 12
GROW_PX = 2
#: a pixel off the snow changed by more than this (grey levels, in any channel) is a change of the scene
CHANGE_LEVELS = 10


def read_snow_alpha(path, frames: list[int]) -> dict[int, np.ndarray]:
    """``{frame: (H, W) bool}`` snow region of the renderer's ``snow.npz`` for recording ``frames``."""
    with np.load(path) as z:
        alpha = z["alpha"]
    thr = ALPHA_SNOW * 255
    return {f: alpha[f] > thr for f in frames if 0 <= f < len(alpha)}


def grow(region: np.ndarray, px: int = GROW_PX) -> np.ndarray:
    """``(H, W)`` bool grown by ``px`` pixels (a square neighbourhood: Chebyshev distance ≤ ``px``)."""
    import cv2  # noqa: PLC0415

    k = np.ones((2 * px + 1, 2 * px + 1), np.uint8)
    return cv2.dilate(region.astype(np.uint8), k) > 0


def detect_snow(img: np.ndarray) -> np.ndarray:
    """``(H, W, 3)`` uint8 → ``(H, W)`` bool: bright blobs against their 7×7 median, grown."""
    import cv2  # noqa: PLC0415

    grey = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
    return grow(grey.astype(np.int16) - cv2.medianBlur(grey, 7) > DETECT_LEVELS)


def on_region(points: np.ndarray, region: np.ndarray) -> np.ndarray:
    """``(N, 2)`` pixel positions (x, y) → ``(N,)`` bool: inside ``region`` ``(H, W)``."""
    if len(points) == 0:
        return np.zeros(0, bool)
    h, w = region.shape
    x = np.clip(np.rint(points[:, 0]).astype(int), 0, w - 1)
    y = np.clip(np.rint(points[:, 1]).astype(int), 0, h - 1)
    return region[y, x]


def change_outside_snow(out: np.ndarray, inp: np.ndarray, snow: np.ndarray) -> dict:
    """How much ``out`` differs from ``inp`` (``(h, w, 3)`` uint8) where ``snow`` (bool) is False:
    ``psnr_off_snow`` (dB, 100 when equal), ``colour_shift`` (grey levels: the largest
    per-channel shift of the mean colour) and ``changed_off_snow`` (the share of those pixels
    changed by more than :data:`CHANGE_LEVELS` in some channel)."""
    off = ~snow
    if not off.any():
        return {"psnr_off_snow": float("nan"), "colour_shift": float("nan"), "changed_off_snow": float("nan")}
    d = out.astype(np.float64)[off] - inp.astype(np.float64)[off]
    mse = float(np.mean(d ** 2))
    return {"psnr_off_snow": 100.0 if mse == 0 else min(100.0, 10 * np.log10(255.0 ** 2 / mse)),
            "colour_shift": float(np.abs(d.mean(axis=0)).max()),
            "changed_off_snow": float(np.mean(np.abs(d).max(axis=1) > CHANGE_LEVELS))}


def change_metrics(outputs: list[np.ndarray], inputs: list[np.ndarray], regions: list[np.ndarray],
                   threads: int = 1) -> dict:
    """Mean over frames of the change outside snow (:func:`change_outside_snow`) of ``outputs``
    against ``inputs`` (the snowy frames the method was given), frames on ``threads`` threads."""
    from .pool import ordered_map  # noqa: PLC0415

    rows = list(ordered_map(lambda a: change_outside_snow(*a), zip(outputs, inputs, regions), threads))
    if not rows:
        return {}
    ps = np.array([r["psnr_off_snow"] for r in rows])
    # the mean colour over the whole sequence: a shift of the palette, not per-frame noise
    return {"psnr_off_snow_vs_input": float(np.nanmean(ps)),
            "colour_shift_off_snow": float(np.nanmax([r["colour_shift"] for r in rows])),
            "changed_off_snow": float(np.nanmean([r["changed_off_snow"] for r in rows]))}


def snow_removed(outputs: list[np.ndarray], inputs: list[np.ndarray], cleans: list, regions: list) -> float | None:
    """The share of the snow's light that ``outputs`` took away on the snow: the sum over every
    frame's snow ``regions`` ``(H, W)`` of input − output, over the same sum of input − clean
    (``(H, W, 3)`` uint8 frames, all channels). 0 for the input itself, 1 for the clean twin;
    above 1 darker than the truth, below 0 brighter than the input. Frames without a clean twin
    or region are left out; None when the snow added no light there."""
    took = added = 0.0
    for out, inp, ref, reg in zip(outputs, inputs, cleans, regions):
        if ref is None or reg is None or ref.shape != inp.shape or not reg.any():
            continue
        i = inp[reg].astype(np.float64)
        took += float((i - out[reg]).sum())
        added += float((i - ref[reg]).sum())
    return took / added if added > 0 else None


def split_summary(rows: list[dict]) -> dict:
    """Means of the per-frame on-snow / on-scene keypoint and inlier counts (where present)."""
    out = {}
    for key in ("keypoints_snow", "keypoints_scene", "inliers_snow", "inliers_scene"):
        v = [r[key] for r in rows if r.get(key) is not None]
        if v:
            name = key.replace("inliers", "matches_inlier") + ("_per_frame" if key.startswith("key") else "_per_pair")
            out[name] = float(np.mean(v))
    return out


def harm_inputs(images: list[np.ndarray], frames: list[int], fps, snow=None, input_video=None):
    """The snow region of each frame for the keypoint/inlier split, the snowy frames the method
    was given (None if unknown) and the region the change outside snow is measured off.

    ``snow``: the renderer's ``snow.npz`` (its alpha is the split's region, grown by ``GROW_PX``
    the change's); else both are detected on the input frames (``input_video``, else ``images``).
    """
    inputs = None
    if input_video is not None:
        from ..clips.video import read_frames  # noqa: PLC0415

        inputs = [f.image for f in read_frames(input_video, fps=fps)][:len(images)]
        if len(inputs) != len(images) or inputs[0].shape != images[0].shape:
            inputs = None
    if snow is not None:
        alpha = read_snow_alpha(snow, frames)
        regions = [alpha.get(f) for f in frames]
        if all(r is not None and r.shape == images[0].shape[:2] for r in regions):
            return regions, inputs, [grow(r) for r in regions]
    detected = [detect_snow(im) for im in (inputs or images)]
    return detected, inputs, detected


def harm_metrics(images, inputs, change_regions, rows, threads: int = 1) -> dict:
    """The split of keypoints/inliers (``rows`` from ``keypoints_per_frame`` with regions) and
    the change outside snow (``change_regions``, from :func:`harm_inputs`) against the inputs
    (when known)."""
    out = split_summary(rows)
    if inputs is not None:
        out.update(change_metrics(images, inputs, change_regions, threads))
    return out
