"""Keypoints and frame-to-frame matches on rendered frames with known geometry."""

from __future__ import annotations

import numpy as np
import pytest

from marinesnow.metrics import features as F
from marinesnow.metrics import synthetic


@pytest.fixture(scope="module")
def rendered():
    images, depths, poses, K = synthetic.render_sequence(4, 400, 225, step=0.04)
    return images, poses, K


def _angle_deg(r: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))))


def test_a_known_relative_pose_is_recovered(rendered):
    images, poses, K = rendered
    det, norm = F.make_detector(F.FeatureOptions())
    p1, d1 = F.detect(images[0], det)
    p2, d2 = F.detect(images[3], det)
    m = F.ratio_matches(d1, d2, norm, 0.8)
    R, t, inliers = F.relative_pose(p1[m[:, 0]], p2[m[:, 1]], K)
    true = np.linalg.inv(poses[3]) @ poses[0]  # camera 1 -> camera 2: x2 = R x1 + t
    t_true = true[:3, 3] / np.linalg.norm(true[:3, 3])
    assert inliers.sum() > 100
    assert _angle_deg(R.T @ true[:3, :3]) < 0.1
    assert np.degrees(np.arccos(np.clip(t @ t_true, -1, 1))) < 1.0


def test_snow_raises_keypoints_and_lowers_inlier_matches(rendered):
    images, poses, K = rendered
    snowy = synthetic.add_snow(images, K, density=1.0, seed=1)
    opts = F.FeatureOptions()
    clean = F.summarize(F.keypoints_per_frame(images, opts, K))
    snow = F.summarize(F.keypoints_per_frame(snowy, opts, K))
    assert snow["keypoints_per_frame"] > 1.2 * clean["keypoints_per_frame"]
    assert snow["matches_inlier_per_pair"] < 0.8 * clean["matches_inlier_per_pair"]
    assert snow["inlier_ratio"] < clean["inlier_ratio"]


def test_rows_per_frame_and_fundamental_fallback(rendered):
    images, _, _ = rendered
    rows = F.keypoints_per_frame(images, F.FeatureOptions(), K=None)
    assert [r["pair"] for r in rows] == [0, 1, 2, 3]
    assert rows[0]["matches_raw"] is None
    for r in rows[1:]:
        assert r["matches_raw"] >= r["matches_inlier"] > 0.8 * r["matches_raw"]


def test_orb_is_not_capped_by_a_feature_budget(rendered):
    images, _, _ = rendered
    rows = F.keypoints_per_frame(images[:1], F.FeatureOptions(detector="orb", fast_threshold=10))
    assert rows[0]["keypoints"] > 500  # OpenCV's default ORB budget; uncapped it finds more
    low = F.keypoints_per_frame(images[:1], F.FeatureOptions(detector="orb", fast_threshold=30))
    assert low[0]["keypoints"] < rows[0]["keypoints"]  # the threshold, not a cap, sets the count


def test_degenerate_inputs_give_no_inliers():
    assert F.verify(np.zeros((5, 2), np.float32), np.zeros((5, 2), np.float32), None, 1.0, 0.999).sum() == 0
    flat = np.full((64, 64, 3), 90, np.uint8)
    rows = F.keypoints_per_frame([flat, flat], F.FeatureOptions())
    assert rows[1] == {"pair": 1, "keypoints": 0, "matches_raw": 0, "matches_inlier": 0}
    with pytest.raises(ValueError, match="unknown detector"):
        F.make_detector(F.FeatureOptions(detector="surf"))
    with pytest.raises(ValueError, match="unknown robust estimator"):
        F.verify(np.random.rand(20, 2).astype(np.float32), np.random.rand(20, 2).astype(np.float32),
                 None, 1.0, 0.999, method="lmeds")


def test_an_opencv_estimator_failure_means_no_inliers():
    """Ten matches of four distinct points (low-texture H.264): MAGSAC's findFundamentalMat raises
    an assertion ("!model.empty()") on these; the pair must just have no inliers."""
    import cv2

    from marinesnow.metrics.features import estimate, verify

    p1 = np.float32([[21.94, 11.94], [61.83, 0.86], [32.33, 1.05], [21.94, 11.94], [47.67, 40.87],
                     [21.94, 11.94], [47.67, 40.87], [32.33, 1.05], [61.83, 0.86], [61.83, 0.86]])
    p2 = np.float32([[21.49, 11.98], [62.07, 1.38], [32.30, 1.10], [21.77, 12.56], [47.51, 41.21],
                     [21.89, 11.96], [47.06, 40.90], [32.31, 0.31], [61.46, 0.63], [61.07, 0.25]])
    assert estimate(cv2.findFundamentalMat, p1, p2, cv2.USAC_MAGSAC, 1.0, 0.999) is None
    mask = verify(p1, p2, None, 1.0, 0.999, min_matches=8, method="magsac")
    assert mask.shape == (10,) and not mask.any()
