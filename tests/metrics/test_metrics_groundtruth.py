"""Ground-truth kernels: PSNR/SSIM, Umeyama Sim(3), ATE, RPE, cloud metrics, trajectory files."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from marinesnow.errors import UserError
from marinesnow.metrics import groundtruth as gt
from marinesnow.metrics import trajectory as tj


def _random_sim3(rng) -> gt.Sim3:
    return gt.Sim3(float(rng.uniform(0.2, 5.0)), Rotation.random(random_state=rng.integers(1 << 31)).as_matrix(),
                   rng.normal(0, 3, 3))


def _trajectory(n: int, rng) -> np.ndarray:
    """A wandering camera: ``(n, 4, 4)`` camera-to-world poses."""
    poses = np.tile(np.eye(4), (n, 1, 1))
    rot = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.05, (n, 3)), 0)).as_matrix()
    poses[:, :3, :3] = rot
    poses[:, :3, 3] = np.cumsum(rng.normal(0, 0.1, (n, 3)) + [0.05, 0, 0.02], 0)
    return poses


# --------------------------------------------------------------------------- PSNR / SSIM


def test_psnr_of_a_known_error():
    a = np.full((20, 30, 3), 100, np.uint8)
    b = a.copy()
    b[..., 0] += 10  # MSE = 100 / 3
    assert gt.psnr(b, a) == pytest.approx(10 * np.log10(255**2 / (100 / 3)))
    assert gt.psnr(a, a) == float("inf")


def _ssim_reference(x: np.ndarray, y: np.ndarray, data_range: float = 255.0) -> float:
    """Slow, obvious SSIM: explicit 11×11 Gaussian windows at every interior pixel."""
    r = gt.SSIM_RADIUS
    k1d = np.exp(-0.5 * (np.arange(-r, r + 1) / gt.SSIM_SIGMA) ** 2)
    win = np.outer(k1d, k1d)
    win /= win.sum()
    c1, c2 = (0.01 * data_range) ** 2, (0.03 * data_range) ** 2
    x, y = x.astype(float), y.astype(float)
    vals = []
    for i in range(r, x.shape[0] - r):
        for j in range(r, x.shape[1] - r):
            px, py = x[i - r:i + r + 1, j - r:j + r + 1], y[i - r:i + r + 1, j - r:j + r + 1]
            mx, my = (win * px).sum(), (win * py).sum()
            vx = (win * (px - mx) ** 2).sum()
            vy = (win * (py - my) ** 2).sum()
            cxy = (win * (px - mx) * (py - my)).sum()
            vals.append((2 * mx * my + c1) * (2 * cxy + c2) / ((mx**2 + my**2 + c1) * (vx + vy + c2)))
    return float(np.mean(vals))


def test_ssim_matches_the_slow_reference():
    rng = np.random.default_rng(1)
    x = rng.integers(0, 256, (24, 27), dtype=np.uint8)
    y = np.clip(x.astype(int) + rng.normal(0, 25, x.shape), 0, 255).astype(np.uint8)
    assert gt.ssim(y, x) == pytest.approx(_ssim_reference(y, x), abs=1e-6)


def test_ssim_known_cases():
    rng = np.random.default_rng(2)
    x = rng.integers(0, 256, (40, 50, 3), dtype=np.uint8)
    assert gt.ssim(x, x) == pytest.approx(1.0)
    # Channels are averaged.
    y = np.clip(x + rng.normal(0, 20, x.shape), 0, 255).astype(np.uint8)
    per_channel = [_ssim_reference(y[..., c], x[..., c]) for c in range(3)]
    assert gt.ssim(y, x) == pytest.approx(np.mean(per_channel), abs=1e-6)
    # Two flat images a, b: no structure term, SSIM = (2ab + C1) / (a² + b² + C1).
    a, b = 80.0, 120.0
    c1 = (0.01 * 255) ** 2
    fa, fb = np.full((30, 30), a), np.full((30, 30), b)
    assert gt.ssim(fa, fb) == pytest.approx((2 * a * b + c1) / (a * a + b * b + c1), abs=1e-4)  # float32
    # An inverted image is anti-correlated: SSIM well below zero.
    assert gt.ssim(255 - x, x) < -0.5
    # More noise, lower SSIM; symmetric in its arguments.
    n1 = np.clip(x + rng.normal(0, 5, x.shape), 0, 255).astype(np.uint8)
    n2 = np.clip(x + rng.normal(0, 30, x.shape), 0, 255).astype(np.uint8)
    assert 1 > gt.ssim(n1, x) > gt.ssim(n2, x) > 0
    assert gt.ssim(n2, x) == pytest.approx(gt.ssim(x, n2))


# --------------------------------------------------------------------------- trajectories


def test_umeyama_recovers_a_similarity():
    rng = np.random.default_rng(3)
    src = rng.normal(0, 1, (30, 3))
    s = _random_sim3(rng)
    fit = gt.umeyama(src, s.apply(src))
    assert fit.scale == pytest.approx(s.scale)
    np.testing.assert_allclose(fit.rotation, s.rotation, atol=1e-9)
    np.testing.assert_allclose(fit.translation, s.translation, atol=1e-9)
    assert np.linalg.det(fit.rotation) == pytest.approx(1.0)


def test_umeyama_rejects_coincident_points():
    with pytest.raises(ValueError):
        gt.umeyama(np.ones((5, 3)), np.zeros((5, 3)))


def test_ate_of_a_trajectory_against_itself_under_a_random_sim3_is_zero():
    rng = np.random.default_rng(4)
    for _ in range(5):
        poses = _trajectory(50, rng)
        s = _random_sim3(rng)
        moved = s.apply_poses(poses)
        res = gt.ate(moved[:, :3, 3], poses[:, :3, 3])
        assert res["rmse"] < 1e-9
        assert res["sim3"].scale == pytest.approx(1 / s.scale)
        # RPE too, once the estimate's scale is undone.
        r = gt.rpe(moved, poses, delta=1, scale=res["sim3"].scale)
        assert r["trans_rmse"] < 1e-9 and r["rot_rmse_deg"] < 1e-5


def test_ate_sees_a_known_error():
    rng = np.random.default_rng(5)
    poses = _trajectory(400, rng)
    noise = rng.normal(0, 0.01, (400, 3))
    res = gt.ate(poses[:, :3, 3] + noise, poses[:, :3, 3], with_scale=False)
    # Alignment absorbs a little of the noise; the rest is the noise's RMS (√3 · 0.01).
    assert res["rmse"] == pytest.approx(np.sqrt(3) * 0.01, rel=0.05)


def test_rpe_sees_a_known_drift():
    rng = np.random.default_rng(6)
    poses = _trajectory(30, rng)
    est = poses.copy()
    # The same extra step of 0.02 along world x at every frame.
    est[:, 0, 3] += 0.02 * np.arange(30)
    r = gt.rpe(est[:, :3, 3], poses[:, :3, 3], delta=1)
    assert r["trans_rmse"] == pytest.approx(0.02)
    r = gt.rpe(est, poses, delta=2)
    assert r["trans_rmse"] == pytest.approx(0.04)
    assert r["rot_rmse_deg"] == pytest.approx(0.0, abs=1e-6)


def test_align_poses_is_determined_on_a_straight_line():
    """Positions on a line leave Umeyama's roll free; the orientations fix it."""
    rng = np.random.default_rng(7)
    poses = np.tile(np.eye(4), (10, 1, 1))
    poses[:, :3, :3] = Rotation.from_euler("x", -60, degrees=True).as_matrix()
    poses[:, 0, 3] = np.arange(10) * 0.1
    s = _random_sim3(rng)
    fit = gt.align_poses(s.apply_poses(poses), poses)
    pts = rng.normal(0, 1, (20, 3))
    np.testing.assert_allclose(fit.apply(s.apply(pts)), pts, atol=1e-9)


# --------------------------------------------------------------------------- clouds


def test_cloud_accuracy_and_completeness():
    rng = np.random.default_rng(8)
    ref = np.column_stack([rng.uniform(0, 1, 5000), rng.uniform(0, 1, 5000), np.zeros(5000)])
    # Half of the area, lifted by 1 mm, plus 10 % of gross outliers.
    half = ref[ref[:, 0] < 0.5] + [0, 0, 0.001]
    out = rng.uniform(0, 1, (len(half) // 9, 3)) + [0, 0, 0.5]
    res = gt.cloud_accuracy_completeness(np.vstack([half, out]), ref, tolerance=0.005)
    assert res["precision"] == pytest.approx(0.9, abs=0.02)
    assert res["completeness"] == pytest.approx(0.5, abs=0.03)
    assert res["accuracy_median"] == pytest.approx(0.001, abs=1e-4)


@pytest.mark.parametrize("threads", [1, 2])
def test_cloud_accuracy_completeness_equals_brute_force_at_any_thread_count(threads):
    rng = np.random.default_rng(threads)
    ref, pts = rng.uniform(0, 1, (400, 3)), rng.uniform(0, 1.2, (300, 3))
    tol, cap = 0.05, 4.0
    d = np.sqrt(((pts[:, None, :] - ref[None, :, :]) ** 2).sum(-1))  # (points, reference)
    acc = np.minimum(d.min(axis=1), cap * tol)
    res = gt.cloud_accuracy_completeness(pts, ref, tol, cap=cap, threads=threads)
    assert res["accuracy_mean"] == pytest.approx(acc.mean(), abs=1e-12)
    assert res["accuracy_median"] == pytest.approx(np.median(acc), abs=1e-12)
    assert res["precision"] == pytest.approx(np.mean(acc <= tol), abs=1e-12)
    assert res["completeness"] == pytest.approx(np.mean(d.min(axis=0) <= tol), abs=1e-12)


def test_cloud_accuracy_completeness_equals_brute_force_off_a_surface():
    """The demo's regime: a reference sampled on a wavy surface (many leaves of the trees) and a
    cloud on it, near it and far off it (past the cap), so both searches and the clip are used."""
    rng = np.random.default_rng(7)
    xy = rng.uniform(0, 1, (3000, 2))
    ref = np.c_[xy, 0.05 * np.sin(6 * xy[:, 0]) * np.cos(4 * xy[:, 1])]
    pts = ref[rng.choice(len(ref), 900)] + rng.normal(0, 1, (900, 3)) * rng.choice([0.002, 0.03, 0.5], (900, 1))
    tol, cap = 0.01, 20.0
    d = np.sqrt(((pts[:, None, :] - ref[None, :, :]) ** 2).sum(-1))
    acc = np.minimum(d.min(axis=1), cap * tol)
    assert 0.2 < np.mean(acc <= tol) < 0.8 and np.mean(acc == cap * tol) > 0.1  # every branch is taken
    res = gt.cloud_accuracy_completeness(pts, ref, tol, cap=cap)
    assert res["accuracy_mean"] == pytest.approx(acc.mean(), abs=1e-12)
    assert res["accuracy_median"] == pytest.approx(np.median(acc), abs=1e-12)
    assert res["precision"] == pytest.approx(np.mean(acc <= tol), abs=1e-12)
    assert res["completeness"] == pytest.approx(np.mean(d.min(axis=0) <= tol), abs=1e-12)


def test_depth_agreement_and_backprojection_round_trip():
    K = np.array([[100.0, 0, 31.5], [0, 100.0, 23.5], [0, 0, 1]])
    pose = np.eye(4)
    pose[:3, 3] = [0.1, -0.2, 0.3]
    depth = np.full((1, 48, 64), 2.0, np.float32)
    depth[0, :10] = 0  # no surface there
    pts = gt.backproject_depths(pose[None], K, depth)
    assert len(pts) == 38 * 64
    err = gt.depth_agreement(pts, pose[None], K, depth)
    assert np.all(err < 1e-6)
    err = gt.depth_agreement(pts + pose[:3, :3] @ [0, 0, 0.1], pose[None], K, depth)
    assert np.all(np.abs(err - 0.05) < 1e-3)


# --------------------------------------------------------------------------- files


def test_tum_round_trip(tmp_path):
    rng = np.random.default_rng(9)
    poses = _trajectory(12, rng)
    stamps = np.arange(12) / 10.0
    tj.write_tum(tmp_path / "p.txt", stamps, poses)
    back = tj.read_tum(tmp_path / "p.txt", fps=10)
    np.testing.assert_array_equal(back.frames, np.arange(12))
    np.testing.assert_allclose(back.poses(), poses, atol=1e-8)


def test_subvo_ground_truth_reader(tmp_path):
    p = tmp_path / "gt1.csv"
    p.write_text("X Position (cm),Z Position (cm)\n0.5,-1.0\n1.5,-2.0\n")
    t = tj.read_trajectory(p, fps=1)
    assert t.unit == "cm" and t.rotations is None
    np.testing.assert_allclose(t.positions, [[0.5, 0, -1.0], [1.5, 0, -2.0]])
    (tmp_path / "bad.csv").write_text("a,b,c\n1,2,3\n")
    with pytest.raises(UserError, match="bad.csv"):
        tj.read_trajectory(tmp_path / "bad.csv", fps=1)


# --------------------------------------------------------------------------- against the libraries


def test_psnr_and_ssim_are_scikit_images():
    from skimage.metrics import peak_signal_noise_ratio, structural_similarity

    rng = np.random.default_rng(7)
    for shape in ((37, 52), (40, 61, 3)):
        x = rng.integers(0, 256, shape, dtype=np.uint8)
        y = np.clip(x + rng.normal(0, 15, shape), 0, 255).astype(np.uint8)
        want = structural_similarity(y, x, data_range=255, gaussian_weights=True, sigma=1.5,
                                     use_sample_covariance=False, channel_axis=-1 if len(shape) == 3 else None)
        assert gt.ssim(y, x) == pytest.approx(want, abs=1e-12)
        assert gt.psnr(y, x) == pytest.approx(peak_signal_noise_ratio(x, y, data_range=255), abs=1e-12)
    # and scikit-image's is the textbook SSIM (the slow reference above), to float rounding
    assert gt.ssim(y[..., 0], x[..., 0]) == pytest.approx(_ssim_reference(y[..., 0], x[..., 0]), abs=1e-9)


def _evo_pair(rng, n=60):
    from evo.core.trajectory import PosePath3D

    poses = _trajectory(n, rng)
    s = _random_sim3(rng)
    est = s.apply_poses(poses)  # an estimate in another frame and scale ...
    est[:, :3, 3] += rng.normal(0, 0.05, (n, 3))  # ... with noise
    return poses, est, PosePath3D(poses_se3=list(poses)), PosePath3D(poses_se3=list(est))


@pytest.mark.parametrize("options", [dict(align=True, correct_scale=True), dict(align=True, correct_scale=False),
                                     dict(align=True, correct_scale=True, n_to_align=20),
                                     dict(align=False, align_origin=True), dict(align=False)])
def test_ate_is_evo_ape(options):
    from evo.core.metrics import PoseRelation
    from evo.main_ape import ape

    poses, est, ref_path, est_path = _evo_pair(np.random.default_rng(3))
    want = ape(ref_path, est_path, PoseRelation.translation_part, **options).stats
    # the positions alone, except for align_origin, which moves the first pose (orientation too)
    e, g = (est, poses) if options.get("align_origin") else (est[:, :3, 3], poses[:, :3, 3])
    res = gt.ate(e, g, with_scale=options.get("correct_scale", False),
                 align=options["align"], n_to_align=options.get("n_to_align", -1),
                 align_origin=options.get("align_origin", False))
    for key in ("rmse", "mean", "median", "max"):
        assert res[key] == pytest.approx(want[key], rel=1e-9, abs=1e-12), key
    assert res["rmse"] > 1e-3  # the noise: nothing trivially zero


def test_rpe_is_evo_rpe():
    from evo.core.metrics import PoseRelation, Unit
    from evo.core.trajectory import PosePath3D
    from evo.main_rpe import rpe

    poses, est, ref_path, _ = _evo_pair(np.random.default_rng(4))
    est[:, :3, :3] = est[:, :3, :3] @ Rotation.from_rotvec(np.random.default_rng(5).normal(0, 0.02, (60, 3))).as_matrix()
    est_path = PosePath3D(poses_se3=list(est))
    for delta in (1, 3):
        kw = dict(delta=delta, delta_unit=Unit.frames, all_pairs=True)
        # main_rpe trims the trajectories it is given to the pairs it used: a fresh copy each
        want_t = rpe(copy.deepcopy(ref_path), copy.deepcopy(est_path), PoseRelation.translation_part, **kw).stats
        want_r = rpe(copy.deepcopy(ref_path), copy.deepcopy(est_path), PoseRelation.rotation_angle_deg, **kw).stats
        res = gt.rpe(est, poses, delta=delta)
        assert res["trans_rmse"] == pytest.approx(want_t["rmse"], rel=1e-9)
        assert res["rot_rmse_deg"] == pytest.approx(want_r["rmse"], rel=1e-9)
        assert res["rot_rmse_deg"] > 0.1
