"""Structure from motion with pycolmap: feature extraction, sequential matching, incremental mapping.

The SfM metrics of a sequence (how much of it a SLAM-like back end can reconstruct):
the fraction of images registered, the number of sparse points, the mean track length and
the mean reprojection error. The poses and sparse points also feed the dense mapping
(:mod:`.dense`) and the trajectory error (:mod:`.groundtruth`).

``incremental_mapping`` returns an empty dict, not an exception, when it finds no initial
pair (snow-covered or textureless input): that is a result (nothing registered), not an
error. With several models (the sequence broke apart) the largest one is used.

The incremental mapper is not a smooth function of its input: on a sequence it usually
reconstructs well, some seeds settle into a bent trajectory (measured on the demo's eval_light,
enhanced: 2 of 8 seeds, 0.86 px reprojection error against 0.30 and an ATE of 0.165 m against
0.0013; unenhanced, 0 of 8). One seed then decides between two methods by luck. ``restarts``
runs the mapper that many times over the same features and matches, with seeds ``seed``,
``seed + 1``, ..., and keeps the best reconstruction by what needs no ground truth: the most
images registered, then the lowest mean reprojection error. Every run's figures are kept
(``stats["sfm_runs"]``).
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np


@dataclass(frozen=True)
class SfmOptions:
    """pycolmap settings (config ``metrics.sfm``).

    ``max_num_features`` is SIFT's budget inside SfM (not a metric, unlike the keypoint
    counts of :mod:`.features`); ``overlap`` is how many following images each image is
    matched with. ``camera_model`` is used when the intrinsics are unknown. The bundle
    adjustment settings trade a little accuracy for time: a global adjustment only when the
    model grew by ``ba_global_ratio`` (COLMAP: 1.1), at most ``ba_global_max_iterations`` /
    ``ba_local_max_iterations`` solver iterations (on SUBVO this halved mapping time and
    left the ATE unchanged to 0.1 mm). ``restarts``: mapper runs with seeds ``seed`` … ``seed +
    restarts − 1``, the best kept (see the module docstring). ``verbose`` lets COLMAP log at INFO level.
    """

    max_image_size: int = 640
    max_num_features: int = 2048
    overlap: int = 4
    camera_model: str = "OPENCV"
    min_num_inliers: int = 15
    init_min_num_inliers: int = 50
    init_min_tri_angle: float = 8.0
    ba_global_ratio: float = 1.5
    ba_global_max_iterations: int = 20
    ba_local_max_iterations: int = 10
    seed: int = 0
    restarts: int = 3
    num_threads: int = 1  # at 1 the same reconstruction every run; more threads round differently
    verbose: bool = False


@dataclass
class SfmResult:
    """A sparse reconstruction expressed per input frame.

    ``frames``: the frame indices given to SfM; ``registered``: the subset it registered,
    in order. ``poses`` maps a registered frame to its camera-to-world ``(4, 4)`` matrix,
    ``cameras`` to ``(K (3, 3), dist (5,) OpenCV coefficients, width, height)``;
    ``points`` ``(P, 3)``, ``colors`` ``(P, 3)`` uint8; ``point_depths`` maps a frame to
    the z-depths ``(Q,)`` of the sparse points it observes. ``stats`` holds the metrics.
    """

    frames: list[int]
    registered: list[int] = field(default_factory=list)
    poses: dict = field(default_factory=dict)
    cameras: dict = field(default_factory=dict)
    points: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    colors: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.uint8))
    point_depths: dict = field(default_factory=dict)
    stats: dict = field(default_factory=dict)
    reconstruction: object = None


def _camera_to_opencv(cam, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """pycolmap camera -> pinhole ``K`` and OpenCV distortion ``(k1, k2, p1, p2, k3)``.

    ``scale`` is the factor the images were resized by for SfM; ``K`` is returned for the
    original size, in OpenCV's pixel convention (pixel centres at integers; COLMAP's are
    at +0.5, and a resize scales COLMAP's continuous coordinates).
    """
    p = np.asarray(cam.params, float)
    model = cam.model_name
    dist = np.zeros(5)
    if model == "SIMPLE_PINHOLE":
        f, cx, cy = p
        fx = fy = f
    elif model == "PINHOLE":
        fx, fy, cx, cy = p
    elif model == "SIMPLE_RADIAL":
        f, cx, cy, k = p
        fx = fy = f
        dist[0] = k
    elif model == "RADIAL":
        f, cx, cy, k1, k2 = p
        fx = fy = f
        dist[:2] = k1, k2
    elif model == "OPENCV":
        fx, fy, cx, cy, k1, k2, p1, p2 = p
        dist[:4] = k1, k2, p1, p2
    else:
        raise ValueError(f"camera model {model} is not supported for dense mapping")
    K = np.array([[fx / scale, 0, cx / scale - 0.5], [0, fy / scale, cy / scale - 0.5], [0, 0, 1.0]])
    return K, dist


def _write_images(images, frames, folder: Path, max_size: int) -> tuple[list[str], float]:
    """Write frames as PNG (lossless, fast compression); returns names and the scale applied."""
    folder.mkdir(parents=True, exist_ok=True)
    names = []
    scale = 1.0
    for f, img in zip(frames, images):
        h, w = img.shape[:2]
        scale = min(1.0, max_size / max(h, w)) if max_size > 0 else 1.0
        if scale < 1.0:
            size = (round(w * scale), round(h * scale))
            img = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
            scale = size[0] / w
        name = f"{int(f):06d}.png"
        cv2.imwrite(str(folder / name), np.ascontiguousarray(img[..., ::-1]), [cv2.IMWRITE_PNG_COMPRESSION, 1])
        names.append(name)
    return names, scale


def run_sfm(images, frames, opts: SfmOptions, K: np.ndarray | None = None,
            workdir: str | os.PathLike | None = None) -> SfmResult:
    """Reconstruct ``images`` (sequence of ``(H, W, 3)`` uint8 RGB) labelled by ``frames``.

    ``K`` (pinhole, in the images' pixels) fixes the intrinsics when known; otherwise one
    shared ``opts.camera_model`` camera is estimated. Images larger than
    ``opts.max_image_size`` are downscaled for SfM; the returned cameras are in the
    *input* images' pixels. ``workdir`` keeps COLMAP's database and model (a temporary
    folder otherwise).
    """
    import pycolmap

    frames = [int(f) for f in frames]
    level = pycolmap.logging.minloglevel
    pycolmap.logging.minloglevel = 0 if opts.verbose else 2
    try:
        return _run(pycolmap, images, frames, opts, K, workdir)
    finally:
        pycolmap.logging.minloglevel = level


def _run(pycolmap, images, frames, opts, K, workdir) -> SfmResult:
    result = SfmResult(frames=frames)
    with tempfile.TemporaryDirectory(prefix="sfm-") as tmp:
        work = Path(workdir) if workdir is not None else Path(tmp)
        work.mkdir(parents=True, exist_ok=True)
        img_dir, db, out = work / "images", work / "database.db", work / "sparse"
        if db.exists():
            db.unlink()
        names, scale = _write_images(images, frames, img_dir, opts.max_image_size)
        by_name = dict(zip(names, frames))

        reader = pycolmap.ImageReaderOptions()
        if K is not None:
            reader.camera_model = "PINHOLE"
            # COLMAP puts pixel centres at +0.5: shift the OpenCV principal point.
            fx, fy = K[0, 0] * scale, K[1, 1] * scale
            cx, cy = (K[0, 2] + 0.5) * scale, (K[1, 2] + 0.5) * scale
            reader.camera_params = f"{fx},{fy},{cx},{cy}"
        else:
            reader.camera_model = opts.camera_model
        extract = pycolmap.FeatureExtractionOptions()
        extract.num_threads = opts.num_threads
        extract.max_image_size = opts.max_image_size if opts.max_image_size > 0 else -1
        extract.sift.max_num_features = opts.max_num_features
        pycolmap.extract_features(db, img_dir, image_names=names, camera_mode=pycolmap.CameraMode.SINGLE,
                                  reader_options=reader, extraction_options=extract, device=pycolmap.Device.cpu)

        matching = pycolmap.FeatureMatchingOptions()
        matching.num_threads = opts.num_threads
        pairing = pycolmap.SequentialPairingOptions()
        pairing.overlap = opts.overlap
        pairing.quadratic_overlap = False
        pairing.num_threads = opts.num_threads
        verification = pycolmap.TwoViewGeometryOptions()
        verification.min_num_inliers = opts.min_num_inliers
        verification.ransac.random_seed = opts.seed
        pycolmap.match_sequential(db, matching_options=matching, pairing_options=pairing,
                                  verification_options=verification, device=pycolmap.Device.cpu)

        n = len(frames)
        runs = []  # (rank key, stats, reconstruction) per mapper run
        for r in range(max(1, opts.restarts)):
            mapping = _mapping_options(pycolmap, opts, fixed_intrinsics=K is not None, seed=opts.seed + r)
            run_dir = out if r == 0 else out / f"restart{r}"
            run_dir.mkdir(parents=True, exist_ok=True)
            models = pycolmap.incremental_mapping(db, img_dir, run_dir, options=mapping)
            rec = max(models.values(), key=lambda m: (m.num_reg_images(), m.num_points3D())) if models else None
            stats = _stats(n, rec, len(models))
            runs.append((_rank(stats), {"seed": opts.seed + r, **stats}, rec))
        best = max(range(len(runs)), key=lambda i: (runs[i][0], -i))  # ties: the first run
        _, stats, rec = runs[best]
        result.stats = {k: v for k, v in stats.items() if k != "seed"}
        if len(runs) > 1:
            result.stats["sfm_runs"] = [s for _, s, _ in runs]
            result.stats["sfm_run_kept"] = best
        if rec is None:
            return result
        result.reconstruction = rec
        ids = {}
        for image_id in rec.reg_image_ids():
            im = rec.image(image_id)
            f = by_name[im.name]
            w2c = np.eye(4)
            w2c[:3, :4] = im.cam_from_world().matrix()
            result.poses[f] = np.linalg.inv(w2c)
            cam = im.camera
            Kc, dist = _camera_to_opencv(cam, scale)
            result.cameras[f] = (Kc, dist, round(cam.width / scale), round(cam.height / scale))
            ids[f] = image_id
        result.registered = sorted(result.poses)
        pids = list(rec.point3D_ids())
        result.points = np.array([rec.point3D(p).xyz for p in pids], float).reshape(-1, 3)
        result.colors = np.array([rec.point3D(p).color for p in pids], np.uint8).reshape(-1, 3)
        for f, image_id in ids.items():
            im = rec.image(image_id)
            xyz = np.array([rec.point3D(p.point3D_id).xyz for p in im.points2D if p.has_point3D()],
                           float).reshape(-1, 3)
            w2c = np.linalg.inv(result.poses[f])
            result.point_depths[f] = xyz @ w2c[2, :3] + w2c[2, 3]
    return result


def _rank(stats: dict) -> tuple:
    """What makes one mapper run better than another without ground truth: more images
    registered, then a lower mean reprojection error (a run with no points ranks last)."""
    err = stats["sfm_reprojection_error_px"]
    return (stats["sfm_registered"], -err if np.isfinite(err) else -np.inf)


def _mapping_options(pycolmap, opts, fixed_intrinsics: bool, seed: int | None = None):
    """COLMAP's incremental mapper, seeded (``seed``, default ``opts.seed``) and bounded as ``opts`` says."""
    seed = opts.seed if seed is None else seed
    mapping = pycolmap.IncrementalPipelineOptions()
    mapping.num_threads = opts.num_threads
    mapping.random_seed = seed
    mapping.min_num_matches = opts.min_num_inliers
    mapping.multiple_models = True
    mapping.mapper.init_min_num_inliers = opts.init_min_num_inliers
    mapping.mapper.init_min_tri_angle = opts.init_min_tri_angle
    mapping.mapper.random_seed = seed
    mapping.triangulation.random_seed = seed
    mapping.ba_global_frames_ratio = opts.ba_global_ratio
    mapping.ba_global_points_ratio = opts.ba_global_ratio
    mapping.ba_global_max_num_iterations = opts.ba_global_max_iterations
    mapping.ba_local_max_num_iterations = opts.ba_local_max_iterations
    mapping.ba_global_max_refinements = 1
    mapping.ba_local_max_refinements = 1
    if fixed_intrinsics:
        mapping.ba_refine_focal_length = False
        mapping.ba_refine_extra_params = False
    return mapping


def _stats(n_images: int, rec, n_models: int) -> dict:
    if rec is None:
        return {"sfm_images": n_images, "sfm_registered": 0, "sfm_registered_fraction": 0.0,
                "sfm_points": 0, "sfm_mean_track_length": float("nan"),
                "sfm_reprojection_error_px": float("nan"), "sfm_models": 0}
    reg = rec.num_reg_images()
    return {
        "sfm_images": n_images,
        "sfm_registered": int(reg),
        "sfm_registered_fraction": float(reg / max(n_images, 1)),
        "sfm_points": int(rec.num_points3D()),
        "sfm_mean_track_length": float(rec.compute_mean_track_length()) if rec.num_points3D() else float("nan"),
        "sfm_reprojection_error_px": float(rec.compute_mean_reprojection_error()) if rec.num_points3D() else float("nan"),
        "sfm_models": int(n_models),
    }
