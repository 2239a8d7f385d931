"""Ground-truth metrics: pixel error against a clean twin, trajectory error, cloud error.

Pure kernels on arrays, no I/O.

* :func:`psnr`, :func:`ssim` — scikit-image's, on images ``(H, W)`` or ``(H, W, C)``, any
  dtype, on a given ``data_range`` (255 for uint8). SSIM is Wang et al. (2004) with an 11-tap
  Gaussian window (sigma 1.5), K1 = 0.01, K2 = 0.03, averaged over the channels and over the
  pixels whose window lies inside the image.
* :func:`umeyama` — the least-squares similarity ``dst ≈ s R src + t`` (evo's Umeyama 1991).
* :func:`ate` — absolute trajectory error after Sim(3) alignment of the positions (evo's APE).
* :func:`rpe` — relative pose error over a fixed frame offset (evo's RPE).
* :func:`cloud_accuracy_completeness`, :func:`depth_agreement` — a dense cloud against the
  true surface (points, or depth maps with their cameras).

Poses are ``(N, 4, 4)`` camera-to-world matrices (OpenCV camera axes: x right, y down,
z forward); positions ``(N, 3)``; units are whatever the ground truth uses (metres for the
rendered sequences, centimetres for SUBVO).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import UserError

# --------------------------------------------------------------------------- pixels


def psnr(img: np.ndarray, ref: np.ndarray, data_range: float = 255.0) -> float:
    """Peak signal-to-noise ratio in dB (scikit-image's); ``inf`` for identical images."""
    from skimage.metrics import peak_signal_noise_ratio

    if img.shape != ref.shape:
        raise ValueError(f"shapes differ: {img.shape} vs {ref.shape}")
    with np.errstate(divide="ignore"):  # identical images: MSE 0, PSNR inf (no warning)
        return float(peak_signal_noise_ratio(ref, img, data_range=data_range))


SSIM_SIGMA = 1.5
SSIM_RADIUS = 5  # int(3.5 * sigma + 0.5): scikit-image's truncation of the Gaussian window


def ssim(img: np.ndarray, ref: np.ndarray, data_range: float = 255.0) -> float:
    """Mean SSIM of ``(H, W)`` or ``(H, W, C)`` images (channels averaged); 1 for identical.

    scikit-image's ``structural_similarity`` with the settings of Wang et al. (2004), the ones
    restoration papers report: Gaussian window sigma 1.5, population covariance, K1 0.01,
    K2 0.03, the mean over the pixels whose window lies inside the image.
    """
    from skimage.metrics import structural_similarity

    if img.shape != ref.shape:
        raise ValueError(f"shapes differ: {img.shape} vs {ref.shape}")
    if min(img.shape[:2]) <= 2 * SSIM_RADIUS:
        raise ValueError(f"image {img.shape[:2]} is too small for an {2 * SSIM_RADIUS + 1}-pixel SSIM window")
    return float(structural_similarity(
        img.astype(np.float64), ref.astype(np.float64), data_range=data_range, gaussian_weights=True,
        sigma=SSIM_SIGMA, use_sample_covariance=False, channel_axis=-1 if img.ndim == 3 else None))


# --------------------------------------------------------------------------- trajectories


@dataclass(frozen=True)
class Sim3:
    """``x -> scale * rotation @ x + translation``."""

    scale: float
    rotation: np.ndarray  # (3, 3)
    translation: np.ndarray  # (3,)

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Transform ``(N, 3)`` points."""
        return self.scale * points @ self.rotation.T + self.translation

    def apply_poses(self, poses: np.ndarray) -> np.ndarray:
        """Transform ``(N, 4, 4)`` camera-to-world poses (rotation and centre; no scale on R)."""
        out = np.array(poses, dtype=np.float64, copy=True)
        out[:, :3, :3] = self.rotation @ poses[:, :3, :3]
        out[:, :3, 3] = self.apply(poses[:, :3, 3])
        return out

    def matrix(self) -> np.ndarray:
        m = np.eye(4)
        m[:3, :3] = self.scale * self.rotation
        m[:3, 3] = self.translation
        return m


def umeyama(src: np.ndarray, dst: np.ndarray, with_scale: bool = True) -> Sim3:
    """Least-squares similarity mapping ``src`` ``(N, D)`` onto ``dst`` ``(N, D)`` (D = 2 or 3).

    evo's ``umeyama_alignment`` (Umeyama 1991, with the reflection fix). Needs ``N >= 2``
    non-coincident points (a rotation about the line through collinear points is then
    arbitrary, which does not change the residuals). ``with_scale=False``: the rigid fit.
    """
    from evo.core.geometry import umeyama_alignment

    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if src.shape != dst.shape or src.ndim != 2 or src.shape[0] < 2:
        raise ValueError(f"need two (N>=2, D) arrays of the same shape, got {src.shape} and {dst.shape}")
    if float(((src - src.mean(0)) ** 2).sum()) <= 1e-300:
        raise ValueError("the source points coincide: no similarity can be estimated")
    rot, trans, scale = umeyama_alignment(src.T, dst.T, with_scale)
    return Sim3(float(scale), rot, trans)


def evo_path(traj: np.ndarray):
    """An evo ``PosePath3D`` of ``(N, 4, 4)`` camera-to-world poses, or of ``(N, 3)`` positions
    (identity orientations: only the translation metrics are meaningful then)."""
    from evo.core.trajectory import PosePath3D

    traj = np.asarray(traj, dtype=np.float64)
    if traj.ndim == 3:
        return PosePath3D(poses_se3=list(traj))
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (len(traj), 1))
    return PosePath3D(positions_xyz=traj, orientations_quat_wxyz=quat)


def ate(est: np.ndarray, gt: np.ndarray, with_scale: bool = True, *, align: bool = True, n_to_align: int = -1,
        align_origin: bool = False) -> dict:
    """Absolute trajectory error of positions ``est`` against ``gt`` (both ``(N, 3)``, or both
    ``(N, 4, 4)`` poses): evo's APE on the translation part, as ``evo_ape --align --correct_scale``
    gives it.

    ``est`` is first aligned to ``gt`` by evo's Umeyama fit — Sim(3), or SE(3) without
    ``with_scale``, on the first ``n_to_align`` positions (-1: all; ``evo_ape --n_to_align``);
    ``align=False`` leaves it as it is, or with ``align_origin`` moves its first pose onto
    ``gt``'s (``--align_origin``). The errors are the distances of matching positions after
    that, in ``gt``'s units. Returns ``rmse``, ``mean``, ``median``, ``max``, ``n``, the
    per-position ``errors`` and the alignment ``sim3``.
    """
    from evo.core.metrics import APE, PoseRelation, StatisticsType

    e, g = evo_path(est), evo_path(gt)
    if e.num_poses != g.num_poses:
        raise ValueError(f"{e.num_poses} estimated positions against {g.num_poses} true ones")
    if align:
        fit = slice(None) if n_to_align < 0 else slice(n_to_align)
        umeyama(e.positions_xyz[fit], g.positions_xyz[fit], with_scale)  # one clear error for a degenerate fit
        rot, trans, scale = e.align(g, correct_scale=with_scale, n=n_to_align)
        sim3 = Sim3(float(scale), rot, trans)
    else:
        sim3 = Sim3(1.0, np.eye(3), np.zeros(3))
        if align_origin:
            m = e.align_origin(g)
            sim3 = Sim3(1.0, m[:3, :3], m[:3, 3])
    ape = APE(PoseRelation.translation_part)
    ape.process_data((g, e))
    stat = ape.get_statistic
    return {"rmse": stat(StatisticsType.rmse), "mean": stat(StatisticsType.mean),
            "median": stat(StatisticsType.median), "max": stat(StatisticsType.max), "n": int(len(ape.error)),
            "errors": np.asarray(ape.error), "sim3": sim3}


def rpe(est: np.ndarray, gt: np.ndarray, delta: int = 1, scale: float = 1.0) -> dict:
    """Relative pose error over ``delta`` frames (Sturm et al. 2012): evo's RPE over every pair
    ``(i, i + delta)`` (``evo_rpe --delta D --delta_unit f --all_pairs``).

    ``est``, ``gt``: ``(N, 4, 4)`` camera-to-world poses, or ``(N, 3)`` positions when
    there are no orientations (SUBVO). ``scale`` multiplies the estimated translations
    (the Sim(3) scale from :func:`ate`, so that a monocular trajectory is compared in
    ``gt``'s units). The error of pair ``(i, j)`` is ``E = (G_i^-1 G_j)^-1 (P_i^-1 P_j)``:
    translation ``|t(E)|`` and the rotation angle of ``E`` in degrees. With positions, that
    is the length of the difference of the displacement vectors, so pass positions already
    aligned by :func:`ate` (``scale`` is then 1); the rotation error is NaN.
    """
    from evo.core.metrics import RPE, PoseRelation, StatisticsType, Unit

    est = np.asarray(est, dtype=np.float64)
    gt = np.asarray(gt, dtype=np.float64)
    if est.shape != gt.shape:
        raise ValueError(f"shapes differ: {est.shape} vs {gt.shape}")
    if est.shape[0] <= delta:
        return {"trans_rmse": float("nan"), "rot_rmse_deg": float("nan"), "n": 0}
    e, g = evo_path(est), evo_path(gt)
    if scale != 1.0:
        e.scale(scale)

    def run(relation):
        m = RPE(relation, delta=delta, delta_unit=Unit.frames, all_pairs=True)
        m.process_data((g, e))
        return m

    t = run(PoseRelation.translation_part)
    out = {"trans_rmse": t.get_statistic(StatisticsType.rmse), "trans_mean": t.get_statistic(StatisticsType.mean),
           "rot_rmse_deg": float("nan"), "n": int(len(t.error))}
    if est.ndim == 3:
        out["rot_rmse_deg"] = run(PoseRelation.rotation_angle_deg).get_statistic(StatisticsType.rmse)
    return out


def align_poses(est: np.ndarray, gt: np.ndarray) -> Sim3:
    """Sim(3) taking estimated camera-to-world poses ``(N, 4, 4)`` onto ``gt``'s frame.

    Unlike a fit to the positions alone, it stays determined when the camera moves on a
    straight line: the rotation is the chordal mean of ``G_i R_i^T`` (both poses in OpenCV
    camera axes), then scale and translation are least squares on the centres. Use it to
    bring a reconstructed cloud into the ground-truth frame.
    """
    m = np.einsum("nij,nkj->ik", gt[:, :3, :3], est[:, :3, :3])
    u, _, vt = np.linalg.svd(m)
    fix = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    rot = u @ fix @ vt
    ce = est[:, :3, 3] @ rot.T
    cg = gt[:, :3, 3]
    ce0, cg0 = ce - ce.mean(0), cg - cg.mean(0)
    denom = float((ce0**2).sum())
    scale = float((ce0 * cg0).sum() / denom) if denom > 1e-300 else 1.0
    trans = cg.mean(0) - scale * ce.mean(0)
    return Sim3(scale, rot, trans)


# --------------------------------------------------------------------------- clouds


def cloud_accuracy_completeness(points: np.ndarray, reference: np.ndarray, tolerance: float,
                                cap: float = 20.0, threads: int = 1) -> dict:
    """Accuracy and completeness of a cloud ``points`` ``(N, 3)`` against ``reference`` ``(M, 3)``.

    Accuracy: distances from each point to its nearest reference point (mean, median) and
    the fraction within ``tolerance`` (precision). Completeness: the fraction of reference
    points with a point within ``tolerance`` (recall). F-score is their harmonic mean
    (Knapitsch et al. 2017, Tanks and Temples). Units are the reference's. Distances are
    searched up to ``cap`` × ``tolerance`` and clipped there (the mean is a truncated mean):
    a nearest-neighbour search for points far from every reference point (water, stray
    outliers) is what made an unbounded search take 10× longer. The points within ``tolerance``
    (most of them) are searched first with that small bound, the rest up to the cap; and the trees
    hold 64 points a leaf (scipy's 16 made the capped search of the points off a surface-like
    reference 3× slower: 8.9 s against 2.8 s for a demo cloud of 342 k points against 461 k).
    Neither changes a distance. ``threads``: the searches' workers, the job's cores (scipy's
    ``workers=-1`` would take every core of the machine beside the other jobs); the figures do
    not depend on it.
    """
    from scipy.spatial import cKDTree

    if len(points) == 0 or len(reference) == 0:
        return {"accuracy_mean": float("nan"), "accuracy_median": float("nan"), "precision": 0.0,
                "completeness": 0.0, "fscore": 0.0, "tolerance": float(tolerance)}
    points, reference = np.asarray(points), np.asarray(reference)
    bound, workers, leaf = cap * tolerance, max(1, int(threads)), 64
    tree = cKDTree(reference, leafsize=leaf)
    d_acc, _ = tree.query(points, k=1, workers=workers, distance_upper_bound=tolerance * 1.0001)
    far = ~(d_acc <= tolerance)  # no reference point within tolerance: search again up to the cap
    if far.any():
        d_acc[far] = tree.query(points[far], k=1, workers=workers, distance_upper_bound=bound)[0]
    d_com, _ = cKDTree(points, leafsize=leaf).query(reference, k=1, workers=workers,
                                                    distance_upper_bound=tolerance * 1.0001)
    d_acc = np.minimum(d_acc, bound)
    prec = float(np.mean(d_acc <= tolerance))
    rec = float(np.mean(d_com <= tolerance))
    f = 2 * prec * rec / (prec + rec) if prec + rec > 0 else 0.0
    return {"accuracy_mean": float(d_acc.mean()), "accuracy_median": float(np.median(d_acc)),
            "precision": prec, "completeness": rec, "fscore": float(f), "tolerance": float(tolerance)}


def depth_agreement(points: np.ndarray, poses: np.ndarray, K: np.ndarray, depths: np.ndarray) -> np.ndarray:
    """Relative depth error of world points ``(N, 3)`` against true depth maps.

    ``poses`` ``(F, 4, 4)`` camera-to-world, ``K`` ``(3, 3)``, ``depths`` ``(F, H, W)`` z-depth
    (0 or non-finite = no surface). For every point, in every frame where it projects onto
    a valid pixel (nearest pixel), the error is ``|z - z_true| / z_true``; the point's error
    is the smallest over frames (it lies on the surface seen by some frame), ``inf`` where
    no frame sees it. Returns ``(N,)`` float64.
    """
    pts = np.asarray(points, dtype=np.float64)
    best = np.full(len(pts), np.inf)
    h, w = depths.shape[1:]
    for pose, dmap in zip(poses, depths):
        w2c = np.linalg.inv(pose)
        pc = pts @ w2c[:3, :3].T + w2c[:3, 3]
        z = pc[:, 2]
        ok = z > 1e-9
        uv = pc[ok] @ K.T
        u = np.rint(uv[:, 0] / uv[:, 2]).astype(np.int64)
        v = np.rint(uv[:, 1] / uv[:, 2]).astype(np.int64)
        inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
        idx = np.flatnonzero(ok)[inside]
        zt = dmap[v[inside], u[inside]].astype(np.float64)
        valid = np.isfinite(zt) & (zt > 0)
        idx, zt = idx[valid], zt[valid]
        err = np.abs(z[idx] - zt) / zt
        best[idx] = np.minimum(best[idx], err)
    return best


def backproject_depths(poses: np.ndarray, K: np.ndarray, depths: np.ndarray, stride: int = 1) -> np.ndarray:
    """World points ``(M, 3)`` of depth maps ``(F, H, W)`` seen from ``poses`` ``(F, 4, 4)``.

    ``stride`` keeps every stride-th pixel in each direction (a lighter reference cloud).
    """
    h, w = depths.shape[1:]
    vv, uu = np.mgrid[0:h:stride, 0:w:stride]
    rays = np.stack([(uu - K[0, 2]) / K[0, 0], (vv - K[1, 2]) / K[1, 1], np.ones_like(uu, float)], -1)
    out = []
    for pose, dmap in zip(poses, depths):
        z = dmap[::stride, ::stride].astype(np.float64)
        ok = np.isfinite(z) & (z > 0)
        pc = rays[ok] * z[ok][:, None]
        out.append(pc @ pose[:3, :3].T + pose[:3, 3])
    return np.concatenate(out) if out else np.zeros((0, 3))


def check_clean_twin(clean, frames: dict, n_frames: int, first_frame: int, width: int, height: int) -> None:
    """A clean twin scores every frame or none: refuse one of another size or length."""
    h, w = next(iter(frames.values())).shape[:2]
    if (w, h) != (width, height):
        raise UserError(clean, f"is {w}x{h} but the video is {width}x{height}: the clean twin must match it")
    missing = [f for f in range(first_frame, first_frame + n_frames) if f not in frames]
    if missing:
        raise UserError(clean, f"has {n_frames - len(missing)} of the video's {n_frames} frames "
                               f"(none for frame {missing[0]}): the clean twin must cover every frame")
