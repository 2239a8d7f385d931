"""Dense mapping: a dense point cloud from posed frames; its number of points is the headline metric.

CPU path (always available): for each registered frame, plane-sweep stereo against its
neighbouring registered frames (fronto-parallel planes uniform in inverse depth, ZNCC
matching cost, sub-plane parabola refinement), then a depth-consistency filter against
the neighbours' depth maps, then point fusion with open3d: back-projection, a voxel grid
(voxel size relative to the median scene depth, so that the count does not depend on
the arbitrary scale of a monocular reconstruction) and statistical outlier removal.

GPU path (pycolmap built with CUDA): COLMAP's ``patch_match_stereo`` and ``stereo_fusion``
on the SfM model, then the same voxel grid and outlier removal, so the counts compare.

Images ``(H, W, 3)`` uint8 RGB; ``K`` ``(3, 3)`` pinhole in OpenCV pixels; poses ``(4, 4)``
camera-to-world; depths ``(H, W)`` float32 z-depth with 0 = no estimate.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class DenseOptions:
    """Config ``metrics.dense``.

    ``scale``: image scale for stereo (0.5 = half resolution). ``num_depths``: planes per
    sweep. ``window``: ZNCC window (pixels, odd). ``search``: how many registered frames
    on each side are candidates; on each side the nearest with a baseline of at least
    ``min_baseline`` × median depth is used. ``min_zncc``: the matching score a depth needs;
    ``min_texture``: the grey-level standard deviation a window needs (ZNCC is undefined
    on flat water). ``consistency``: relative depth agreement with a neighbour's depth map;
    ``min_consistent``: how many neighbours must agree. ``voxel``: voxel size as a fraction
    of the median depth. ``outlier_neighbors``/``outlier_std``: open3d statistical outlier
    removal (0 neighbours = off). ``backend``: ``auto`` (COLMAP on CUDA if available), ``cpu``
    or ``colmap``.
    """

    scale: float = 0.5
    num_depths: int = 48
    window: int = 7
    search: int = 3
    min_baseline: float = 0.03
    min_zncc: float = 0.6
    min_texture: float = 2.0
    consistency: float = 0.01
    min_consistent: int = 1
    voxel: float = 0.004
    outlier_neighbors: int = 16
    outlier_std: float = 2.0
    depth_margin: float = 1.3
    backend: str = "auto"


def scaled_intrinsics(K: np.ndarray, scale: float) -> np.ndarray:
    """``K`` for an image resized by ``scale`` (OpenCV pixel centres at integers)."""
    Ks = K.astype(float).copy()
    Ks[0, 0] *= scale
    Ks[1, 1] *= scale
    Ks[0, 2] = (K[0, 2] + 0.5) * scale - 0.5
    Ks[1, 2] = (K[1, 2] + 0.5) * scale - 0.5
    return Ks


def _box(a: np.ndarray, win: int) -> np.ndarray:
    return cv2.boxFilter(a, cv2.CV_32F, (win, win), borderType=cv2.BORDER_REFLECT)


def plane_sweep(ref: np.ndarray, K_ref: np.ndarray, pose_ref: np.ndarray, sources: list,
                depth_min: float, depth_max: float, opts: DenseOptions) -> tuple[np.ndarray, np.ndarray]:
    """Depth ``(H, W)`` float32 (0 = rejected) and best ZNCC score ``(H, W)`` of a grey ``ref``.

    ``sources``: list of ``(grey (H', W') uint8/float32, K (3, 3), pose (4, 4))``. For each of
    ``opts.num_depths`` fronto-parallel planes (uniform in inverse depth over
    ``[depth_min, depth_max]``) every source is warped into ``ref`` by the plane's
    homography; the cost is the ZNCC over ``opts.window`` pixels, averaged over the
    sources that see the pixel. The best plane is refined by a parabola through its
    neighbours' scores (in inverse depth).
    """
    h, w = ref.shape
    win = opts.window
    r = ref.astype(np.float32)
    mr = _box(r, win)
    vr = np.maximum(_box(r * r, win) - mr * mr, 0)
    inv_d = np.linspace(1.0 / depth_min, 1.0 / depth_max, opts.num_depths)
    kinv = np.linalg.inv(K_ref)
    rels = []
    for img, K_s, pose_s in sources:
        rel = np.linalg.inv(pose_s) @ pose_ref  # ref camera -> source camera
        rels.append((img.astype(np.float32), K_s, rel[:3, :3], rel[:3, 3]))
    n = np.array([0.0, 0.0, 1.0])
    scores = np.empty((opts.num_depths, h, w), np.float32)
    ones = np.ones_like(r)
    for k, inv in enumerate(inv_d):
        acc = np.zeros((h, w), np.float32)
        cnt = np.zeros((h, w), np.float32)
        for img, K_s, R, t in rels:
            H = K_s @ (R + np.outer(t, n) * inv) @ kinv  # ref pixel -> source pixel, plane z = 1/inv
            flags = cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP
            ws = cv2.warpPerspective(img, H, (w, h), flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            valid = cv2.warpPerspective(ones, H, (w, h), flags=flags, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            mw = _box(ws, win)
            vw = np.maximum(_box(ws * ws, win) - mw * mw, 0)
            cov = _box(r * ws, win) - mr * mw
            zncc = cov / np.sqrt(vr * vw + 1e-6)
            ok = _box(valid, win) > 0.999
            acc += np.where(ok, zncc, 0)
            cnt += ok
        scores[k] = np.where(cnt > 0, acc / np.maximum(cnt, 1), -1.0)
    best = scores.argmax(0)
    s_best = np.take_along_axis(scores, best[None], 0)[0]
    # Parabola through (k-1, k, k+1) for a sub-plane estimate of the inverse depth.
    km, kp = np.clip(best - 1, 0, opts.num_depths - 1), np.clip(best + 1, 0, opts.num_depths - 1)
    s_m = np.take_along_axis(scores, km[None], 0)[0]
    s_p = np.take_along_axis(scores, kp[None], 0)[0]
    denom = s_m - 2 * s_best + s_p
    interior = (best > 0) & (best < opts.num_depths - 1) & (denom < -1e-6)
    off = np.where(interior, 0.5 * (s_m - s_p) / np.where(interior, denom, -1.0), 0.0)
    step = inv_d[1] - inv_d[0] if opts.num_depths > 1 else 0.0
    inv_best = inv_d[best] + off * step
    depth = np.where(inv_best > 0, 1.0 / np.maximum(inv_best, 1e-12), 0).astype(np.float32)
    keep = interior & (s_best >= opts.min_zncc) & (np.sqrt(vr) >= opts.min_texture)
    depth[~keep] = 0
    return depth, s_best


def consistent_mask(depth: np.ndarray, K: np.ndarray, pose: np.ndarray, others: list,
                    tol: float) -> np.ndarray:
    """Number of neighbours ``(H, W)`` int whose depth map agrees with ``depth``.

    ``others``: ``(depth (H', W'), K, pose)``. A pixel agrees with a neighbour when its 3-D
    point, projected into the neighbour, lands on a pixel whose depth is within ``tol``
    (relative) of the point's depth there.
    """
    h, w = depth.shape
    vv, uu = np.mgrid[0:h, 0:w].astype(np.float32)
    z = depth
    pc = np.stack([(uu - K[0, 2]) / K[0, 0] * z, (vv - K[1, 2]) / K[1, 1] * z, z], -1).reshape(-1, 3)
    count = np.zeros(h * w, np.int32)
    valid = z.ravel() > 0
    for d_o, K_o, pose_o in others:
        rel = np.linalg.inv(pose_o) @ pose
        po = pc @ rel[:3, :3].T + rel[:3, 3]
        zo = po[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.rint(K_o[0, 0] * po[:, 0] / zo + K_o[0, 2])
            v = np.rint(K_o[1, 1] * po[:, 1] / zo + K_o[1, 2])
        ho, wo = d_o.shape
        ins = valid & (zo > 0) & (u >= 0) & (u < wo) & (v >= 0) & (v < ho)
        idx = np.flatnonzero(ins)
        dz = d_o[v[idx].astype(np.int64), u[idx].astype(np.int64)]
        agree = (dz > 0) & (np.abs(dz - zo[idx]) <= tol * dz)
        count[idx[agree]] += 1
    return count.reshape(h, w)


def _pick_sources(order: list, k: int, centres: dict, median_depth: float, opts: DenseOptions) -> list:
    """Per side, the nearest registered frame with enough baseline (or the farthest candidate)."""
    picked = []
    c0 = centres[order[k]]
    for side in (-1, 1):
        cand = [order[j] for j in range(k + side, k + side * (opts.search + 1), side) if 0 <= j < len(order)]
        if not cand:
            continue
        good = [f for f in cand if np.linalg.norm(centres[f] - c0) >= opts.min_baseline * median_depth]
        picked.append(good[0] if good else cand[-1])
    return picked


def depth_maps(images: dict, cameras: dict, poses: dict, depth_ranges: dict, opts: DenseOptions,
               progress=None, threads: int = 1) -> dict:
    """Filtered depth maps of every posed frame.

    ``images``: frame -> RGB uint8 (original size, undistorted); ``cameras``: frame -> ``K``;
    ``poses``: frame -> camera-to-world; ``depth_ranges``: frame -> ``(near, far)``.
    Returns frame -> ``(depth (h, w) float32 at opts.scale, K at opts.scale, image at opts.scale)``.
    The frames' sweeps and consistency checks run on ``threads`` threads (each frame's alone;
    the same maps for any ``threads``).
    """
    from .pool import opencv_threads, ordered_map  # noqa: PLC0415

    order = sorted(poses)
    if len(order) < 2:
        return {}
    grey, small, Ks = {}, {}, {}
    for f in order:
        img = images[f]
        h, w = img.shape[:2]
        size = (max(1, round(w * opts.scale)), max(1, round(h * opts.scale)))
        im = cv2.resize(img, size, interpolation=cv2.INTER_AREA) if opts.scale != 1 else img
        small[f] = im
        grey[f] = cv2.cvtColor(im, cv2.COLOR_RGB2GRAY)
        Ks[f] = scaled_intrinsics(cameras[f], size[0] / w)
    centres = {f: poses[f][:3, 3] for f in order}
    med = float(np.median([np.sqrt(a * b) for a, b in depth_ranges.values()]))

    def sweep(k):
        f = order[k]
        src = _pick_sources(order, k, centres, med, opts)
        near, far = depth_ranges[f]
        return plane_sweep(grey[f], Ks[f], poses[f], [(grey[s], Ks[s], poses[s]) for s in src], near, far, opts)[0]

    def keep(k):
        f = order[k]
        nbrs = [order[j] for j in range(max(0, k - opts.search), min(len(order), k + opts.search + 1)) if j != k]
        cnt = consistent_mask(raw[f], Ks[f], poses[f], [(raw[o], Ks[o], poses[o]) for o in nbrs], opts.consistency)
        return np.where(cnt >= opts.min_consistent, raw[f], 0).astype(np.float32)

    raw = {}
    # OpenCV's own threads at one whatever ``threads`` is: its box filters sum rows per stripe, so
    # its thread count moved the maps by float rounding (1e-11 of the fused cloud, measured)
    with opencv_threads(1):
        for f, d in zip(order, ordered_map(sweep, range(len(order)), threads)):
            raw[f] = d
            if progress is not None:
                progress(1)
        kept = list(ordered_map(keep, range(len(order)), threads))
    return {f: (d, Ks[f], small[f]) for f, d in zip(order, kept)}


def fuse(maps: dict, poses: dict, opts: DenseOptions):
    """Fuse depth maps into an open3d point cloud (voxel grid + outlier removal).

    ``maps``: frame -> ``(depth, K, image)`` as from :func:`depth_maps`. Returns
    ``(open3d.geometry.PointCloud, stats)``; ``stats`` has the voxel size and the counts
    before and after each step.
    """
    pts, cols, zs = [], [], []
    for f, (d, K, img) in maps.items():
        vv, uu = np.nonzero(d > 0)
        z = d[vv, uu].astype(np.float64)
        pc = np.stack([(uu - K[0, 2]) / K[0, 0] * z, (vv - K[1, 2]) / K[1, 1] * z, z], 1)
        pts.append(pc @ poses[f][:3, :3].T + poses[f][:3, 3])
        cols.append(img[vv, uu])
        zs.append(z)
    return fuse_points(np.concatenate(pts) if pts else np.zeros((0, 3)),
                       np.concatenate(cols) if cols else np.zeros((0, 3), np.uint8),
                       float(np.median(np.concatenate(zs))) if zs and sum(map(len, zs)) else 0.0, opts)


def fuse_points(points: np.ndarray, colors: np.ndarray, median_depth: float, opts: DenseOptions):
    """Voxel-grid merge and statistical outlier removal of ``points`` ``(N, 3)`` with ``colors`` uint8."""
    import open3d as o3d

    pcd = o3d.geometry.PointCloud()
    stats = {"dense_depth_pixels": int(len(points)), "dense_median_depth": median_depth}
    if len(points) == 0:
        stats.update(dense_voxel=float("nan"), dense_points_voxel=0, dense_points=0)
        return pcd, stats
    pcd.points = o3d.utility.Vector3dVector(points.astype(np.float64))
    pcd.colors = o3d.utility.Vector3dVector(colors.astype(np.float64) / 255.0)
    voxel = opts.voxel * median_depth
    pcd = pcd.voxel_down_sample(voxel)
    stats["dense_voxel"] = float(voxel)
    stats["dense_points_voxel"] = int(len(pcd.points))
    if opts.outlier_neighbors > 0 and len(pcd.points) > opts.outlier_neighbors:
        pcd, _ = pcd.remove_statistical_outlier(nb_neighbors=opts.outlier_neighbors, std_ratio=opts.outlier_std)
    stats["dense_points"] = int(len(pcd.points))
    return pcd, stats


def depth_ranges_from_sparse(point_depths: dict, frames, margin: float) -> dict:
    """``(near, far)`` per frame from the z-depths of the sparse points it sees (1st–99th percentile,
    widened by ``margin``); frames with fewer than 10 points get the range over all frames."""
    everything = np.concatenate([np.asarray(point_depths.get(f, []), float) for f in frames] or [np.zeros(0)])
    everything = everything[everything > 0]
    if len(everything) < 10:
        raise ValueError("too few sparse points to bound the depth range")
    g = (np.percentile(everything, 1) / margin, np.percentile(everything, 99) * margin)
    out = {}
    for f in frames:
        z = np.asarray(point_depths.get(f, []), float)
        z = z[z > 0]
        out[f] = (np.percentile(z, 1) / margin, np.percentile(z, 99) * margin) if len(z) >= 10 else g
    return out


def undistort(image: np.ndarray, K: np.ndarray, dist: np.ndarray) -> np.ndarray:
    """``image`` without lens distortion, same ``K`` (no-op for zero distortion)."""
    if not np.any(dist):
        return image
    return cv2.undistort(image, K, dist)


def use_colmap(opts: DenseOptions) -> bool:
    """Whether the COLMAP (CUDA) path runs: ``colmap`` always, ``auto`` when pycolmap has CUDA."""
    if opts.backend not in ("auto", "cpu", "colmap"):
        raise ValueError(f"unknown dense backend {opts.backend!r} (auto, cpu or colmap)")
    if opts.backend == "cpu":
        return False
    import pycolmap

    if opts.backend == "colmap" and not pycolmap.has_cuda:
        raise ValueError("dense backend 'colmap' needs pycolmap built with CUDA (this one is not); use 'cpu' or 'auto'")
    return bool(pycolmap.has_cuda)


def dense_from_sfm(images: dict, sfm, opts: DenseOptions, workdir=None, progress=None, threads: int = 1):
    """Dense cloud of an :class:`~.sfm.SfmResult`: ``(open3d PointCloud, stats)``.

    ``images``: frame -> RGB uint8 at the size SfM's cameras refer to. CPU path: undistort
    with SfM's camera, plane-sweep depth maps bounded by the sparse points each frame sees,
    consistency filter, point fusion (frames on ``threads`` threads: the same maps). COLMAP
    path: ``workdir`` must be the SfM work folder (its ``images/`` and ``sparse/``).
    """
    if len(sfm.registered) < 2:
        import open3d as o3d

        return o3d.geometry.PointCloud(), {"dense_backend": "none", "dense_frames": len(sfm.registered),
                                           "dense_depth_pixels": 0, "dense_points_voxel": 0, "dense_points": 0,
                                           "dense_voxel": float("nan"), "dense_median_depth": float("nan")}
    if use_colmap(opts):
        pcd, stats = colmap_dense(sfm, workdir, opts)
        stats["dense_backend"] = "colmap"
        stats["dense_frames"] = len(sfm.registered)
        return pcd, stats
    und = {f: undistort(images[f], sfm.cameras[f][0], sfm.cameras[f][1]) for f in sfm.registered}
    cams = {f: sfm.cameras[f][0] for f in sfm.registered}
    ranges = depth_ranges_from_sparse(sfm.point_depths, sfm.registered, opts.depth_margin)
    maps = depth_maps(und, cams, sfm.poses, ranges, opts, progress=progress, threads=threads)
    pcd, stats = fuse(maps, sfm.poses, opts)
    stats["dense_backend"] = "cpu"
    stats["dense_frames"] = len(sfm.registered)
    return pcd, stats


def colmap_dense(sfm, workdir, opts: DenseOptions):
    """COLMAP's PatchMatch stereo and fusion (CUDA), then the same voxel grid and outlier removal."""
    from pathlib import Path

    import open3d as o3d
    import pycolmap

    if workdir is None:
        raise ValueError("the COLMAP dense path needs the SfM work folder")
    work = Path(workdir)
    sparse = work / "sparse_best"
    sparse.mkdir(parents=True, exist_ok=True)
    sfm.reconstruction.write(sparse)
    mvs = work / "mvs"
    size = max(1, round(max(sfm.cameras[sfm.registered[0]][2:]) * opts.scale))
    undist = pycolmap.UndistortCameraOptions()
    undist.max_image_size = size
    pycolmap.undistort_images(mvs, sparse, work / "images", undistort_options=undist)
    pm = pycolmap.PatchMatchOptions()
    pm.max_image_size = size
    pm.geom_consistency = True
    pycolmap.patch_match_stereo(mvs, options=pm)
    fused = mvs / "fused.ply"
    fo = pycolmap.StereoFusionOptions()
    fo.min_num_pixels = opts.min_consistent + 1
    pycolmap.stereo_fusion(fused, mvs, output_type="PLY", options=fo)
    pcd = o3d.io.read_point_cloud(str(fused))
    pts = np.asarray(pcd.points)
    cols = (np.asarray(pcd.colors) * 255).astype(np.uint8) if pcd.has_colors() else np.zeros_like(pts, np.uint8)
    depths = np.concatenate([np.asarray(v, float) for v in sfm.point_depths.values()])
    return fuse_points(pts, cols, float(np.median(depths[depths > 0])) if len(depths) else 1.0, opts)


def write_ply(path, pcd) -> None:
    """Write an open3d point cloud as binary PLY (float32 xyz, uint8 rgb), atomically.

    Written here rather than by open3d, which refuses an empty cloud: an enhancement that
    leaves nothing to reconstruct must still produce its (empty) ``.ply``.
    """
    from ..outputs import atomic_output

    pts = np.asarray(pcd.points, np.float32).reshape(-1, 3)
    if pcd.has_colors():
        cols = np.clip(np.asarray(pcd.colors) * 255 + 0.5, 0, 255).astype(np.uint8).reshape(-1, 3)
    else:
        cols = np.zeros((len(pts), 3), np.uint8)
    rec = np.empty(len(pts), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"),
                                     ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    rec["x"], rec["y"], rec["z"] = pts.T
    rec["red"], rec["green"], rec["blue"] = cols.T
    header = ("ply\nformat binary_little_endian 1.0\ncomment marinesnow dense cloud\n"
              f"element vertex {len(pts)}\nproperty float x\nproperty float y\nproperty float z\n"
              "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n")
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(header.encode("ascii"))
            fh.write(rec.tobytes())
