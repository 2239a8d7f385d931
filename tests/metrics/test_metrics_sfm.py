"""pycolmap SfM: rendered frames (known poses), a failure that must not raise, and real SUBVO footage."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from marinesnow.clips.video import read_video
from marinesnow.metrics import groundtruth, sfm, synthetic, trajectory


@pytest.fixture(scope="module")
def scene():
    images, depths, poses, K = synthetic.render_sequence(12, 320, 180, step=0.06, seed=3)
    return images, poses, K


def test_sfm_recovers_the_rendered_trajectory(scene):
    images, poses, K = scene
    # Known intrinsics, then self-calibration with a one-distortion-parameter model and with the
    # default OPENCV model. (From 8 frames self-calibration was fragile: one run in six settled
    # on f = 5x the truth; 12 frames were stable.)
    for known, model, f_tol in ((K, "OPENCV", 1e-9), (None, "SIMPLE_RADIAL", 0.03), (None, "OPENCV", 0.03)):
        rec = sfm.run_sfm(images, range(10, 22), sfm.SfmOptions(max_image_size=0, camera_model=model), K=known)
        assert rec.stats["sfm_registered_fraction"] == 1.0
        assert rec.stats["sfm_points"] > 500 and rec.stats["sfm_mean_track_length"] > 3
        assert rec.stats["sfm_reprojection_error_px"] < 1.0
        est = np.stack([rec.poses[f][:3, 3] for f in rec.registered])
        res = groundtruth.ate(est, poses[:, :3, 3])
        path = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1).sum()
        assert res["rmse"] < 0.005 * path
        f = rec.cameras[10][0][0, 0]
        assert f == pytest.approx(K[0, 0], rel=f_tol)
        # Sparse depths per frame are positive (points in front of the camera).
        assert all(np.all(rec.point_depths[f] > 0) for f in rec.registered)


def test_no_initial_pair_is_an_empty_result_not_an_error():
    rng = np.random.default_rng(0)
    noise = rng.integers(0, 256, (4, 120, 160, 3), dtype=np.uint8)
    rec = sfm.run_sfm(noise, [0, 1, 2, 3], sfm.SfmOptions())
    assert rec.registered == [] and rec.stats["sfm_registered_fraction"] == 0.0
    assert rec.stats["sfm_points"] == 0 and np.isnan(rec.stats["sfm_reprojection_error_px"])


SUBVO_START, SUBVO_FRAMES = 100, 40


def test_sfm_on_real_underwater_footage(subvo, record_property, capsys):
    """SUBVO frames 100–139 (1 s apart, about 1 m of travel): ≥ 80 % registered; ATE in cm.

    The intrinsics are estimated (the dataset's calibration is unusable): the default OPENCV
    camera. Across the four 40-frame windows at 0, 40, 100, 160 this gave 10.3, 1.9, 4.6 and
    1.7 cm; this window is neither the best nor the worst.
    """
    images = read_video(subvo / "images", SUBVO_START, SUBVO_START + SUBVO_FRAMES, fps=1)
    frames = list(range(SUBVO_START, SUBVO_START + SUBVO_FRAMES))
    rec = sfm.run_sfm(images, frames, sfm.SfmOptions())  # the config's defaults
    assert rec.stats["sfm_registered_fraction"] >= 0.8
    gt = trajectory.read_subvo(subvo / "gt1.csv").select(rec.registered)
    est = np.stack([rec.poses[f][:3, 3] for f in rec.registered])
    res = groundtruth.ate(est, gt.positions)
    record_property("subvo_ate_rmse_cm", res["rmse"])
    with capsys.disabled():
        print(f"\nSUBVO frames {frames[0]}-{frames[-1]}: registered {rec.stats['sfm_registered']}/{len(frames)}, "
              f"ATE RMSE {res['rmse']:.2f} cm (authors' VO: 7 cm)")
    # Not a target, a tripwire: a broken pipeline is off by the path length (~110 cm).
    assert res["rmse"] < 10.0


def test_a_mapper_run_ranks_by_registered_images_then_reprojection_error():
    def stats(reg, err):
        return {"sfm_registered": reg, "sfm_reprojection_error_px": err}

    ranked = sorted([stats(27, 0.86), stats(26, 0.2), stats(27, 0.30), stats(0, float("nan"))], key=sfm._rank)
    assert [(s["sfm_registered"], s["sfm_reprojection_error_px"]) for s in ranked[1:]] == [(26, 0.2), (27, 0.86),
                                                                                          (27, 0.30)]
    assert ranked[0]["sfm_registered"] == 0


def test_restarts_run_the_mapper_with_successive_seeds_and_keep_the_best(scene):
    images, poses, K = scene
    opts = sfm.SfmOptions(max_image_size=0, num_threads=1, seed=5, restarts=1)
    single = sfm.run_sfm(images, range(10, 22), opts)
    rec = sfm.run_sfm(images, range(10, 22), dataclasses.replace(opts, restarts=3))
    runs = rec.stats["sfm_runs"]
    assert [r["seed"] for r in runs] == [5, 6, 7]
    assert len({r["sfm_reprojection_error_px"] for r in runs}) > 1  # the seeds take effect
    # the first run is the single run (the same seed over the same matches)
    assert {k: v for k, v in runs[0].items() if k != "seed"} == single.stats
    kept = runs[rec.stats["sfm_run_kept"]]
    assert sfm._rank(kept) == max(sfm._rank(r) for r in runs)
    assert {k: v for k, v in kept.items() if k != "seed"} == {
        k: v for k, v in rec.stats.items() if k not in ("sfm_runs", "sfm_run_kept")}
    # the poses and points are the kept run's
    assert len(rec.points) == rec.stats["sfm_points"] and len(rec.registered) == rec.stats["sfm_registered"]
    assert "sfm_runs" not in single.stats
