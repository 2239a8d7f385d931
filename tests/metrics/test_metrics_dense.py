"""Dense mapping on a rendered scene with known geometry: the points lie on the true surface."""

from __future__ import annotations

import numpy as np
import pytest

from marinesnow.metrics import dense, groundtruth, sfm, synthetic


@pytest.fixture(scope="module")
def scene():
    images, depths, poses, K = synthetic.render_sequence(8, 320, 180, step=0.06)
    return images, depths, poses, K


def test_dense_points_lie_on_the_true_surface_with_true_poses(scene):
    images, depths, poses, K = scene
    n = len(images)
    ranges = {i: (float(depths[i].min()) / 1.3, float(depths[i].max()) * 1.3) for i in range(n)}
    opts = dense.DenseOptions()
    maps = dense.depth_maps({i: images[i] for i in range(n)}, {i: K for i in range(n)},
                            {i: poses[i] for i in range(n)}, ranges, opts)
    pcd, stats = dense.fuse(maps, {i: poses[i] for i in range(n)}, opts)
    pts = np.asarray(pcd.points)
    assert stats["dense_points"] == len(pts) > 20_000  # not empty: a dense cloud, not a sparse one
    err = groundtruth.depth_agreement(pts, poses, K, depths)
    assert np.mean(err <= 0.02) >= 0.9
    assert len(pcd.colors) == len(pts)


def test_the_pipeline_cloud_from_sfm_poses_lies_on_the_true_surface(scene, tmp_path):
    images, depths, poses, K = scene
    rec = sfm.run_sfm(images, range(len(images)), sfm.SfmOptions(max_image_size=0), K=K)
    assert rec.registered == list(range(len(images)))
    pcd, stats = dense.dense_from_sfm({i: images[i] for i in rec.registered}, rec, dense.DenseOptions(backend="cpu"))
    assert stats["dense_backend"] == "cpu" and stats["dense_points"] > 20_000
    est = np.stack([rec.poses[f] for f in rec.registered])
    align = groundtruth.align_poses(est, poses[rec.registered])
    err = groundtruth.depth_agreement(align.apply(np.asarray(pcd.points)), poses, K, depths)
    assert np.mean(err <= 0.02) >= 0.9
    dense.write_ply(tmp_path / "d.ply", pcd)
    import open3d as o3d

    assert len(o3d.io.read_point_cloud(str(tmp_path / "d.ply")).points) == stats["dense_points"]


def test_the_count_does_not_depend_on_the_reconstruction_scale(scene):
    """A monocular reconstruction has an arbitrary scale; the voxel follows the median depth."""
    images, depths, poses, K = scene
    n = 5
    opts = dense.DenseOptions(outlier_neighbors=0)
    counts = []
    for s in (1.0, 7.0):
        p = poses[:n].copy()
        p[:, :3, 3] *= s
        ranges = {i: (float(depths[i].min()) * s / 1.3, float(depths[i].max()) * s * 1.3) for i in range(n)}
        maps = dense.depth_maps({i: images[i] for i in range(n)}, {i: K for i in range(n)},
                                {i: p[i] for i in range(n)}, ranges, opts)
        counts.append(dense.fuse(maps, {i: p[i] for i in range(n)}, opts)[1]["dense_points"])
    assert counts[1] == pytest.approx(counts[0], rel=0.02)


def test_too_few_registered_frames_give_an_empty_cloud(tmp_path):
    empty = sfm.SfmResult(frames=[0, 1, 2])
    pcd, stats = dense.dense_from_sfm({}, empty, dense.DenseOptions(backend="cpu"))
    assert stats["dense_points"] == 0 and len(pcd.points) == 0
    dense.write_ply(tmp_path / "empty.ply", pcd)  # open3d itself refuses to write an empty cloud
    assert b"element vertex 0\n" in (tmp_path / "empty.ply").read_bytes()
    with pytest.raises(ValueError, match="backend"):
        dense.use_colmap(dense.DenseOptions(backend="gpu"))
