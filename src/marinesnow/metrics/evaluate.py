"""All metrics of one sequence × enhancement method: the unit of work of the ``metrics`` rule.

:func:`evaluate` reads the (enhanced) video once and writes into ``out_dir``:

* ``frames.csv`` — per frame: keypoints, matches with the previous frame (raw, inliers),
  and PSNR/SSIM against the clean twin where there is one;
* ``trajectory.txt`` — the SfM camera-to-world poses (TUM; SfM's arbitrary scale);
* ``dense.ply`` — the dense point cloud;
* ``metrics.json`` — the summary figures (flat, see :data:`SUMMARY_KEYS`), the time each
  metric took, and what was measured how.

Ground truth (:class:`GroundTruth`) is optional, piece by piece: a clean twin gives
PSNR/SSIM, a trajectory gives ATE/RPE, depth maps with intrinsics and poses give the
cloud's accuracy and completeness.
"""

from __future__ import annotations

import csv
import dataclasses
import logging
import math
import os
import time
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

import numpy as np

from .. import config as msconfig
from ..clips.video import probe, read_frames
from ..errors import UserError
from ..metrics import dense as dense_mod
from ..metrics import features as feat_mod
from ..metrics import groundtruth as gt_mod
from ..metrics import harm as harm_mod
from ..metrics import sfm as sfm_mod
from ..metrics import stability as stability_mod
from ..outputs import atomic_output, write_json
from .gtfiles import GroundTruth, load_ground_truth, read_depths, read_intrinsics
from .pool import ordered_map
from .trajectory import write_tum

__all__ = ["GroundTruth", "GroundTruthOptions", "MetricsOptions", "evaluate", "load_ground_truth", "read_depths",
           "read_intrinsics"]

log = logging.getLogger("marinesnow.metrics")

# --------------------------------------------------------------------------- options


@dataclass(frozen=True)
class GroundTruthOptions:
    """Config ``metrics.groundtruth``: evo's ATE alignment (``ate_correct_scale``: Sim(3), else
    SE(3); ``ate_n_to_align``: fit on the first n poses, -1 all), RPE frame offset (in SfM images),
    the cloud and depth tolerances (relative to the median true depth), and the pixel stride of
    the reference cloud back-projected from the true depth maps."""

    ate_correct_scale: bool = True
    ate_n_to_align: int = -1
    rpe_delta: int = 1
    cloud_tolerance: float = 0.02
    depth_tolerance: float = 0.02
    reference_stride: int = 2


@dataclass(frozen=True)
class MetricsOptions:
    """The whole ``metrics`` config section (defaults: the schema's; a test checks they agree).

    ``max_frames``: use at most this many frames of a sequence (0 = all). ``features_stride``:
    measure features on every k-th frame. ``sfm_stride`` / ``sfm_max_images``: SfM on every
    k-th frame, at most this many (then evenly spaced over the sequence; 0 = no cap).
    """

    threads: int = 1  # pycolmap is deterministic only at 1 (see the schema)
    max_frames: int = 0
    features_stride: int = 1
    sfm_stride: int = 3
    sfm_max_images: int = 40
    features: feat_mod.FeatureOptions = field(default_factory=feat_mod.FeatureOptions)
    sfm: sfm_mod.SfmOptions = field(default_factory=sfm_mod.SfmOptions)
    dense: dense_mod.DenseOptions = field(default_factory=dense_mod.DenseOptions)
    groundtruth: GroundTruthOptions = field(default_factory=GroundTruthOptions)

    @classmethod
    def from_config(cls, section: dict | None, seed: int = 0, where: str = "config") -> MetricsOptions:
        """Build from the config's ``metrics`` mapping (missing keys: the schema's defaults);
        unknown keys are a :class:`UserError`."""
        section = msconfig.section("metrics", section, where)
        nested = {"features": feat_mod.FeatureOptions, "sfm": sfm_mod.SfmOptions,
                  "dense": dense_mod.DenseOptions, "groundtruth": GroundTruthOptions}
        kwargs = {}
        for name, kind in nested.items():
            sub = dict(section.pop(name, None) or {})
            if name == "sfm":
                for key in ("stride", "max_images"):
                    if key in sub:
                        kwargs[f"sfm_{key}"] = sub.pop(key)
                sub.setdefault("seed", seed)
                if "threads" in section:
                    sub.setdefault("num_threads", section["threads"])
            if name == "features" and "stride" in sub:
                kwargs["features_stride"] = sub.pop("stride")
            kwargs[name] = _build(kind, sub, f"{where}: key 'metrics.{name}")
        top = {f.name for f in dataclasses.fields(cls)} - set(nested) - {"features_stride", "sfm_stride", "sfm_max_images"}
        extra = sorted(set(section) - top)
        if extra:
            raise UserError(where, f"key 'metrics': unknown key(s) {', '.join(map(repr, extra))} "
                                   f"(allowed: {', '.join(sorted(top | set(nested)))})")
        opts = cls(**section, **kwargs)
        if opts.features.detector not in feat_mod.DETECTORS:
            raise UserError(where, f"key 'metrics.features.detector': {opts.features.detector!r} is not one of "
                                   f"{', '.join(feat_mod.DETECTORS)}")
        if opts.dense.backend not in ("auto", "cpu", "colmap"):
            raise UserError(where, f"key 'metrics.dense.backend': {opts.dense.backend!r} is not one of auto, cpu, colmap")
        return opts

    def to_json(self) -> dict:
        return dataclasses.asdict(self)


def _build(kind, values: dict, where: str):
    names = {f.name for f in dataclasses.fields(kind)}
    extra = sorted(set(values) - names)
    if extra:
        raise UserError(where.split(": ")[0], f"{where.split(': ', 1)[1]}': unknown key(s) "
                                              f"{', '.join(map(repr, extra))} (allowed: {', '.join(sorted(names))})")
    return kind(**values)


# --------------------------------------------------------------------------- ground truth


#: The figures of one sequence × method that the summary table holds, in column order.
SUMMARY_KEYS = [
    "frames", "keypoints_per_frame", "matches_raw_per_pair", "matches_inlier_per_pair", "inlier_ratio",
    "sfm_images", "sfm_registered", "sfm_registered_fraction", "sfm_points", "sfm_mean_track_length",
    "sfm_reprojection_error_px", "dense_points", "psnr", "ssim", "ate_rmse", "ate_unit", "rpe_trans_rmse",
    "rpe_rot_rmse_deg", "dense_accuracy_median", "dense_completeness", "dense_fscore", "dense_within_depth_tol",
    "keypoints_snow_per_frame", "keypoints_scene_per_frame", "matches_inlier_snow_per_pair",
    "matches_inlier_scene_per_pair", "psnr_off_snow_vs_input", "colour_shift_off_snow", "changed_off_snow",
    "warp_error", "warp_pairs", "snow_removed",
    "time_total_s",
]


def _sfm_indices(n: int, stride: int, cap: int) -> list[int]:
    idx = list(range(0, n, max(1, stride)))
    if cap and len(idx) > cap:
        idx = sorted({round(i * (n - 1) / (cap - 1)) for i in range(cap)}) if cap > 1 else [0]
    return idx


def evaluate(video: str | os.PathLike, out_dir: str | os.PathLike, opts: MetricsOptions,
             gt_files: dict | None = None, fps=None, first_frame: int = 0, labels: dict | None = None,
             input_video=None, skip: int = 0, count: int = 0) -> dict:
    """Measure ``video`` and write the outputs listed in the module docstring into ``out_dir``.

    ``gt_files``: optional paths ``clean``, ``poses``, ``intrinsics``, ``depth`` (see
    :func:`load_ground_truth`); ``first_frame``: the recording frame index of the video's
    first frame (to find it in the ground truth); ``labels``: e.g. sequence and method names
    for the JSON; ``input_video``: the snowy video the method was given, ``gt_files["snow"]`` the
    renderer's snow layer (:mod:`marinesnow.metrics.harm`); ``skip``, ``count``: the sequence's
    frames in ``video`` (the clean twin is a whole recording). Returns ``metrics.json``'s content.
    """
    import cv2

    cv2.setNumThreads(max(1, opts.threads))
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    t_all = time.perf_counter()

    t0 = time.perf_counter()
    snow = (gt_files := dict(gt_files or {})).pop("snow", None)
    images, fps = _decode(video, fps, opts.max_frames, skip, count)
    n = len(images)
    h, w = images[0].shape[:2]
    frames = [first_frame + i for i in range(n)]
    gt = load_ground_truth(n, first_frame, fps, w, h, **gt_files)
    regions, inputs, change_regions = harm_mod.harm_inputs(images, frames, fps, snow, input_video)
    timings["decode"] = time.perf_counter() - t0
    log.info("%s: %d frames %dx%d at %s fps (%.1f s to decode)", video, n, w, h, fps, timings["decode"])

    # 1. keypoints and frame-to-frame matches
    t0 = time.perf_counter()
    fidx, rows, feats = _features(images, regions, inputs, change_regions, gt.K, opts)
    timings["features"] = time.perf_counter() - t0
    log.info("features: %.0f keypoints/frame, %.0f raw / %.0f inlier matches per pair (%.1f s)",
             feats["keypoints_per_frame"], feats["matches_raw_per_pair"], feats["matches_inlier_per_pair"],
             timings["features"])

    # 2. SfM
    t0 = time.perf_counter()
    sidx = _sfm_indices(n, opts.sfm_stride, opts.sfm_max_images)
    rec = sfm_mod.run_sfm([images[i] for i in sidx], [frames[i] for i in sidx], opts.sfm, K=gt.K,
                          workdir=out / ".sfm" if dense_mod.use_colmap(opts.dense) else None)
    timings["sfm"] = time.perf_counter() - t0
    log.info("sfm: %d/%d images registered, %d points (%.1f s)", rec.stats["sfm_registered"],
             rec.stats["sfm_images"], rec.stats["sfm_points"], timings["sfm"])

    # 3. dense
    t0 = time.perf_counter()
    pcd, dstats = dense_mod.dense_from_sfm({f: images[f - first_frame] for f in rec.registered}, rec,
                                           opts.dense, workdir=out / ".sfm", threads=opts.threads)
    dense_mod.write_ply(out / "dense.ply", pcd)
    timings["dense"] = time.perf_counter() - t0
    log.info("dense: %d points (%s, %.1f s)", dstats["dense_points"], dstats["dense_backend"], timings["dense"])

    # 4. ground truth
    t0 = time.perf_counter()
    gtm, per_frame = _ground_truth_metrics(images, frames, rec, np.asarray(pcd.points), gt, opts.groundtruth, regions,
                                           threads=opts.threads, inputs=inputs)
    timings["groundtruth"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_all

    _write_frames_csv(out / "frames.csv", frames, fidx, rows, per_frame)
    _write_trajectory(out / "trajectory.txt", rec, fps)

    metrics = {**feats, **rec.stats, **dstats, **gtm, "time_total_s": timings["total"]}
    result = {
        **(labels or {}), "video": str(video), "fps": str(fps), "first_frame": first_frame, "width": w, "height": h,
        "detector": opts.features.describe(), "sfm_frames": [frames[i] for i in sidx],
        "sfm_registered_frames": rec.registered,
        "ground_truth": {k: (str(v) if v is not None else None) for k, v in {**gt_files, "snow": snow}.items()},
        "metrics": _clean_json(metrics), "timings_s": {k: round(v, 3) for k, v in timings.items()},
        "options": opts.to_json(),
    }
    write_json(out / "metrics.json", result)
    log.info("metrics in %.1f s: %s", timings["total"],
             ", ".join(f"{k} {v:.1f} s" for k, v in timings.items() if k != "total"))
    return result


def _features(images, regions, inputs, change_regions, K, opts: MetricsOptions):
    """Step 1: the frames measured (every ``features_stride``-th), their keypoint/match rows, and
    the summary with the snow/scene split (``regions``) and the change outside snow (outside
    ``change_regions``)."""
    fidx = list(range(0, len(images), max(1, opts.features_stride)))
    rows = feat_mod.keypoints_per_frame((images[i] for i in fidx), opts.features, K, [regions[i] for i in fidx],
                                        threads=opts.threads)
    feats = {**feat_mod.summarize(rows), **harm_mod.harm_metrics(images, inputs, change_regions, rows,
                                                                      threads=opts.threads)}
    return fidx, rows, feats


def _decode(video, fps, max_frames: int, skip: int = 0, count: int = 0) -> tuple[list[np.ndarray], Fraction]:
    """The frames of ``video`` after the first ``skip`` (``count`` of them, 0: to the end; at most
    ``max_frames``, 0: all) and its fps; at least 2 frames."""
    fps = Fraction(probe(video, fps).fps)
    images = [f.image for f in read_frames(video, fps=fps)][skip:skip + count if count else None]
    if max_frames:
        images = images[:max_frames]
    if len(images) < 2:
        raise UserError(video, f"has {len(images)} frame(s); the metrics need at least 2")
    return images, fps


def _write_trajectory(path: Path, rec, fps: Fraction) -> None:
    """The SfM camera trajectory as a TUM file (a header only when nothing registered)."""
    if rec.registered:
        stamps = np.array([f / float(fps) for f in rec.registered])
        write_tum(path, stamps, np.stack([rec.poses[f] for f in rec.registered]))
    else:
        with atomic_output(path) as tmp:
            tmp.write_text("# timestamp tx ty tz qx qy qz qw  (SfM registered no image)\n")


def _clean_json(d: dict) -> dict:
    """NaN/inf -> None (valid JSON), numpy scalars -> Python, in nested dicts and lists too
    (``sfm_runs``)."""
    def clean(v):
        if isinstance(v, (np.floating, float)):
            return float(v) if math.isfinite(float(v)) else None
        if isinstance(v, np.integer):
            return int(v)
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        return v

    return clean(d)


def _ground_truth_metrics(images, frames, rec, points, gt: GroundTruth, opts: GroundTruthOptions, regions=None,
                          threads: int = 1, inputs=None):
    # the warping error on the static scene needs only the true geometry, not the reconstruction
    m: dict = stability_mod.temporal_stability(images, frames, gt, regions)
    per_frame: dict[int, tuple[float, float]] = {}
    if gt.clean is not None:
        pairs = [(f, img, gt.clean.get(f)) for f, img in zip(frames, images)]
        pairs = [(f, img, ref) for f, img, ref in pairs if ref is not None and ref.shape == img.shape]
        scores = ordered_map(lambda p: (gt_mod.psnr(p[1], p[2]), gt_mod.ssim(p[1], p[2])), pairs, threads)
        per_frame = {f: s for (f, _, _), s in zip(pairs, scores)}
        if per_frame:
            ps = np.array([v[0] for v in per_frame.values()])
            m["psnr"] = float(np.mean(ps[np.isfinite(ps)])) if np.isfinite(ps).any() else float("inf")
            m["ssim"] = float(np.mean([v[1] for v in per_frame.values()]))
        if inputs is not None and regions is not None:
            m["snow_removed"] = harm_mod.snow_removed(images, inputs, [gt.clean.get(f) for f in frames], regions)
    align = None
    if gt.trajectory is not None:
        have = set(int(f) for f in gt.trajectory.frames)
        reg = [f for f in rec.registered if f in have]
        m["ate_unit"] = gt.trajectory.unit
        m["ate_frames"] = len(reg)
        if len(reg) >= 3:
            g = gt.trajectory.select(reg)
            est = np.stack([rec.poses[f] for f in reg])
            res = gt_mod.ate(est[:, :3, 3], g.positions, opts.ate_correct_scale, n_to_align=opts.ate_n_to_align)
            m["ate_rmse"], m["ate_median"], m["ate_max"] = res["rmse"], res["median"], res["max"]
            m["ate_scale"] = res["sim3"].scale
            if g.rotations is not None:
                r = gt_mod.rpe(est, g.poses(), delta=opts.rpe_delta, scale=res["sim3"].scale)
                align = gt_mod.align_poses(est, g.poses())
            else:
                r = gt_mod.rpe(res["sim3"].apply(est[:, :3, 3]), g.positions, delta=opts.rpe_delta)
                align = res["sim3"]
            m["rpe_trans_rmse"], m["rpe_rot_rmse_deg"] = r["trans_rmse"], r["rot_rmse_deg"]
    if (gt.depths is not None and len(gt.depths) and gt.K is not None and gt.trajectory is not None
            and gt.trajectory.rotations is not None and align is not None):
        try:
            dposes = gt.trajectory.select(gt.depth_frames).poses()
        except KeyError as missing:
            log.warning("no dense-map ground truth: the trajectory has no pose for depth frame %s", missing)
            dposes = None
        if dposes is not None:
            h, w = images[0].shape[:2]
            Kd = dense_mod.scaled_intrinsics(gt.K, gt.depths.shape[2] / w)
            pts = align.apply(points) if len(points) else points
            valid = gt.depths[np.isfinite(gt.depths) & (gt.depths > 0)]
            med = float(np.median(valid)) if len(valid) else float("nan")
            ref = gt_mod.backproject_depths(dposes, Kd, gt.depths, stride=opts.reference_stride)
            acc = gt_mod.cloud_accuracy_completeness(pts, ref, opts.cloud_tolerance * med, threads=threads)
            m["dense_accuracy_median"] = acc["accuracy_median"]
            m["dense_accuracy_mean"] = acc["accuracy_mean"]
            m["dense_precision"] = acc["precision"]
            m["dense_completeness"] = acc["completeness"]
            m["dense_fscore"] = acc["fscore"]
            m["dense_tolerance"] = acc["tolerance"]
            if len(pts):
                err = gt_mod.depth_agreement(pts, dposes, Kd, gt.depths)
                m["dense_within_depth_tol"] = float(np.mean(err <= opts.depth_tolerance))
    return m, per_frame


def _write_frames_csv(path: Path, frames, fidx, rows, per_frame) -> None:
    feat = {frames[i]: r for i, r in zip(fidx, rows)}
    with atomic_output(path) as tmp:
        with open(tmp, "w", newline="") as fh:
            wr = csv.writer(fh)
            wr.writerow(["frame", "keypoints", "matches_raw", "matches_inlier", "psnr", "ssim"])
            for f in frames:
                r = feat.get(f, {})
                p = per_frame.get(f)

                def cell(v):
                    return "" if v is None else v

                wr.writerow([f, cell(r.get("keypoints")), cell(r.get("matches_raw")), cell(r.get("matches_inlier")),
                             "" if p is None else f"{p[0]:.4f}", "" if p is None else f"{p[1]:.6f}"])
