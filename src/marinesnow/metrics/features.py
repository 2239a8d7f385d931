"""Per-frame features: keypoints per frame and frame-to-frame matches (raw and verified).

The paper's first two SLAM-relevance metrics. Keypoints come from an OpenCV detector
whose count is *not* capped by a feature budget (a top-N cap would hide the extra
keypoints that snow produces): SIFT with ``nfeatures=0`` (the default), or ORB on FAST
corners with a threshold and an effectively unlimited count. (AKAZE left OpenCV's main
modules in 5.x, so it is not offered.) Matches are nearest
neighbours in descriptor space that pass Lowe's ratio test; the verified (inlier) matches
are those consistent with one two-view geometry found by a robust estimator (MAGSAC++ by
default, or classic RANSAC): the essential matrix when the intrinsics are known, else the
fundamental matrix.

Images are ``(H, W, 3)`` uint8 RGB or ``(H, W)`` uint8 grey; points ``(N, 2)`` float32 pixels.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

DETECTORS = ("sift", "orb")
_ORB_UNCAPPED = 1_000_000  # ORB keeps the best N by Harris score; N this large keeps them all


@dataclass(frozen=True)
class FeatureOptions:
    """Detector and matcher settings (config ``metrics.features``)."""

    detector: str = "sift"
    sift_contrast_threshold: float = 0.04
    sift_edge_threshold: float = 10.0
    fast_threshold: int = 20
    ratio: float = 0.8
    ransac: str = "magsac"
    ransac_threshold_px: float = 1.0
    ransac_confidence: float = 0.999
    min_matches: int = 8

    def describe(self) -> str:
        """One line for the report: which detector, with which threshold, uncapped."""
        if self.detector == "sift":
            return (f"SIFT (OpenCV, no feature cap, contrast threshold {self.sift_contrast_threshold}, "
                    f"edge threshold {self.sift_edge_threshold})")
        return f"ORB on FAST corners (threshold {self.fast_threshold}, no top-N cap)"


#: Robust estimators: MAGSAC++ (OpenCV's USAC; its final model is refined, so poses are
#: accurate) or the classic RANSAC (no refinement: on rendered views its essential matrix
#: was 5° off in translation direction where MAGSAC++ was 0.04° off).
RANSAC_METHODS = {"magsac": cv2.USAC_MAGSAC, "ransac": cv2.RANSAC}


def _method(name: str) -> int:
    try:
        return RANSAC_METHODS[name]
    except KeyError:
        raise ValueError(f"unknown robust estimator {name!r} (one of {', '.join(RANSAC_METHODS)})") from None


def make_detector(opts: FeatureOptions):
    """The OpenCV ``Feature2D`` for ``opts.detector`` and its descriptor norm."""
    if opts.detector == "sift":
        det = cv2.SIFT_create(nfeatures=0, contrastThreshold=opts.sift_contrast_threshold,
                              edgeThreshold=opts.sift_edge_threshold)
        return det, cv2.NORM_L2
    if opts.detector == "orb":
        return cv2.ORB_create(nfeatures=_ORB_UNCAPPED, fastThreshold=opts.fast_threshold), cv2.NORM_HAMMING
    raise ValueError(f"unknown detector {opts.detector!r} (one of {', '.join(DETECTORS)})")


def to_gray(image: np.ndarray) -> np.ndarray:
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)


def detect(image: np.ndarray, detector) -> tuple[np.ndarray, np.ndarray | None]:
    """Keypoint positions ``(N, 2)`` float32 and descriptors ``(N, D)`` (None when N = 0)."""
    kps, desc = detector.detectAndCompute(to_gray(image), None)
    pts = np.array([k.pt for k in kps], np.float32).reshape(-1, 2)
    return pts, desc


def ratio_matches(desc1, desc2, norm: int, ratio: float) -> np.ndarray:
    """Indices ``(M, 2)`` of matches ``desc1[i] -> desc2[j]`` passing Lowe's ratio test."""
    if desc1 is None or desc2 is None or len(desc1) < 2 or len(desc2) < 2:
        return np.zeros((0, 2), np.int64)
    knn = cv2.BFMatcher(norm).knnMatch(desc1, desc2, k=2)
    good = [(m[0].queryIdx, m[0].trainIdx) for m in knn
            if len(m) == 2 and m[0].distance < ratio * m[1].distance]
    return np.array(good, np.int64).reshape(-1, 2)


def estimate(fn, *args, **kwargs):
    """``fn(*args, **kwargs)`` for an OpenCV estimator (findFundamentalMat, findEssentialMat,
    recoverPose, ...), or ``None`` when it fails: on degenerate input (a few matches, duplicate
    points of low-texture video) OpenCV raises assertions, and a failed fit means no inliers for
    the pair, never a crash. ``None`` is also what OpenCV returns for "no model found"."""
    try:
        return fn(*args, **kwargs)
    except cv2.error:
        return None


def verify(p1: np.ndarray, p2: np.ndarray, K: np.ndarray | None, threshold_px: float,
           confidence: float, min_matches: int = 8, method: str = "magsac") -> np.ndarray:
    """Inlier mask ``(M,)`` bool of matched points under RANSAC two-view geometry.

    Essential matrix (five-point) when ``K`` is given, else the fundamental matrix (eight-
    point); ``threshold_px`` is the epipolar distance in pixels. Fewer than
    ``min_matches`` matches, or a failed fit, gives no inliers.
    """
    m = len(p1)
    if m < max(min_matches, 8 if K is None else 5):
        return np.zeros(m, bool)
    if K is not None:
        res = estimate(cv2.findEssentialMat, p1, p2, K, method=_method(method), prob=confidence,
                       threshold=threshold_px)
    else:
        res = estimate(cv2.findFundamentalMat, p1, p2, _method(method), threshold_px, confidence)
    e, mask = res if res is not None else (None, None)
    if e is None or mask is None or len(mask) != m:
        return np.zeros(m, bool)
    return mask.ravel().astype(bool)


def relative_pose(p1: np.ndarray, p2: np.ndarray, K: np.ndarray, threshold_px: float = 1.0,
                  confidence: float = 0.999, method: str = "magsac") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rotation ``(3, 3)``, unit translation ``(3,)`` and inlier mask of view 2 relative to view 1.

    ``x2 = R x1 + t`` for a point in the two camera frames (OpenCV's ``recoverPose``
    convention), from the RANSAC essential matrix and the cheirality check.
    """
    res = estimate(cv2.findEssentialMat, p1, p2, K, method=_method(method), prob=confidence, threshold=threshold_px)
    if res is None or res[0] is None:
        raise ValueError("no essential matrix could be estimated")
    e, mask = res
    pose = estimate(cv2.recoverPose, e[:3], p1, p2, K, mask=mask)
    if pose is None:
        raise ValueError("no relative pose could be recovered")
    _, r, t, mask = pose
    return r, t.ravel() / np.linalg.norm(t), mask.ravel().astype(bool)


def keypoints_per_frame(frames: Iterable[np.ndarray], opts: FeatureOptions,
                        K: np.ndarray | None = None, regions=None, threads: int = 1) -> list[dict]:
    """Per frame: its keypoint count and, for the pair (previous frame, this frame), the raw
    (ratio-test) and inlier (RANSAC-verified) match counts.

    Returns one dict per frame with ``keypoints``, ``matches_raw``, ``matches_inlier``
    (the last two ``None`` for the first frame). ``frames`` may be a generator: only two
    frames are held at a time (a few more with ``threads``). ``regions`` (one ``(H, W)`` bool
    snow region per frame, or None) adds ``keypoints_snow``/``keypoints_scene`` and
    ``inliers_snow``/``inliers_scene`` (an inlier counts by its position in the later frame).
    ``threads``: frames detected at once (each thread with its own detector, OpenCV's own
    threads at one meanwhile); the matching and its RANSAC stay in order in the calling
    thread, so the counts do not depend on it.
    """
    from .pool import opencv_threads, ordered_map  # noqa: PLC0415

    _, norm = make_detector(opts)
    local = threading.local()

    def detect_one(img):
        if not hasattr(local, "det"):
            local.det = make_detector(opts)[0]
        return detect(img, local.det)

    rows: list[dict] = []
    prev = None
    regions = iter(regions) if regions is not None else None
    with opencv_threads(1) if threads > 1 else contextlib.nullcontext():
        for i, (pts, desc) in enumerate(ordered_map(detect_one, frames, threads)):
            region = next(regions, None) if regions is not None else None
            rows.append(_row(i, pts, desc, prev, region, norm, opts, K))
            prev = (pts, desc)
    return rows


def _row(i: int, pts, desc, prev, region, norm: int, opts: FeatureOptions, K) -> dict:
    """Frame ``i``'s row of :func:`keypoints_per_frame`: its keypoints ``pts``/``desc``, matched
    with the previous frame's (``prev``, None for the first) and split by the snow ``region``."""
    from .harm import on_region  # noqa: PLC0415

    row = {"pair": i, "keypoints": int(len(pts)), "matches_raw": None, "matches_inlier": None}
    if region is not None:
        snow = on_region(pts, region)
        row["keypoints_snow"], row["keypoints_scene"] = int(snow.sum()), int((~snow).sum())
    if prev is not None:
        mi = ratio_matches(prev[1], desc, norm, opts.ratio)
        inl = verify(prev[0][mi[:, 0]], pts[mi[:, 1]], K, opts.ransac_threshold_px,
                     opts.ransac_confidence, opts.min_matches, opts.ransac)
        row["matches_raw"] = int(len(mi))
        row["matches_inlier"] = int(inl.sum())
        if region is not None:
            snow_in = on_region(pts[mi[inl, 1]], region) if len(mi) else np.zeros(0, bool)
            row["inliers_snow"], row["inliers_scene"] = int(snow_in.sum()), int((~snow_in).sum())
    return row


def summarize(rows: list[dict]) -> dict:
    """Means and medians of the per-frame counts, and the mean inlier ratio of the pairs."""
    kp = np.array([r["keypoints"] for r in rows], float)
    raw = np.array([r["matches_raw"] for r in rows if r["matches_raw"] is not None], float)
    inl = np.array([r["matches_inlier"] for r in rows if r["matches_inlier"] is not None], float)
    ratio = inl / np.maximum(raw, 1)
    nan = float("nan")
    return {
        "frames": int(len(kp)),
        "keypoints_per_frame": float(kp.mean()) if len(kp) else nan,
        "keypoints_per_frame_median": float(np.median(kp)) if len(kp) else nan,
        "matches_raw_per_pair": float(raw.mean()) if len(raw) else nan,
        "matches_inlier_per_pair": float(inl.mean()) if len(inl) else nan,
        "matches_inlier_per_pair_median": float(np.median(inl)) if len(inl) else nan,
        "inlier_ratio": float(ratio.mean()) if len(ratio) else nan,
    }
