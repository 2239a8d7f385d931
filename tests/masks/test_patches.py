"""Static-patch scoring: window means against direct slices, candidate grids, greedy selection."""

from __future__ import annotations

import numpy as np
import pytest

from marinesnow.errors import UserError
from marinesnow.masks.patches import Analysis, AutoSettings, candidate_boxes, choose_auto, score_boxes

S = AutoSettings(scale=2, stride=4, max_change=2.0, max_drift=3.0, max_moving=0.05, max_dark=0.01, min_snow=0.01)


def analysis(rng, h=20, w=30, moving_cols=None):
    change = rng.uniform(0, 1, (h, w)).astype(np.float32)
    drift = rng.uniform(0, 1, (h, w)).astype(np.float32)
    if moving_cols is not None:
        change[:, moving_cols] = 9
    moving = ((change > S.max_change) | (drift > S.max_drift)).astype(np.float32)
    return Analysis(2, 2 * w, 2 * h, 50, change, drift, rng.uniform(0, 0.005, (h, w)).astype(np.float32),
                    rng.uniform(0, 0.05, (h, w)).astype(np.float32), moving)


def test_window_scores_equal_direct_means():
    rng = np.random.default_rng(0)
    a = analysis(rng)
    boxes = [[0, 0, 10, 8], [7, 3, 13, 9], [50, 30, 10, 10], [1, 1, 59, 39]]  # odd boxes round outwards
    for box, sc in zip(boxes, score_boxes(a, boxes, S)):
        x, y, w, h = box
        sl = np.s_[y // 2: -(-(y + h) // 2), x // 2: -(-(x + w) // 2)]
        assert sc.change == pytest.approx(a.change[sl].mean(), abs=1e-4)
        assert sc.drift == pytest.approx(a.drift[sl].mean(), abs=1e-4)
        assert sc.snow == pytest.approx(a.snow[sl].mean(), abs=1e-6)
        assert sc.dark == pytest.approx(a.dark[sl].mean(), abs=1e-6)
        assert sc.moving == 0 and sc.static


def test_candidate_grid_covers_the_edges():
    boxes = candidate_boxes(100, 50, 30, 20, 16)
    xs = sorted({b[0] for b in boxes})
    ys = sorted({b[1] for b in boxes})
    assert xs == [0, 16, 32, 48, 64, 70] and ys == [0, 16, 30]
    assert all(b[0] + 30 <= 100 and b[1] + 20 <= 50 for b in boxes)
    assert candidate_boxes(30, 20, 30, 20, 16) == [[0, 0, 30, 20]]


def test_choose_auto_avoids_motion_and_overlap():
    rng = np.random.default_rng(1)
    a = analysis(rng, moving_cols=slice(12, 18))  # full-res columns 24..35 move
    chosen, cands = choose_auto(a, (16, 16), 4, S, "snow_clips.x")
    assert 1 <= len(chosen) <= 4 and len(cands) > len(chosen)
    for c in chosen:
        x, _, w, _ = c.box
        assert x + w <= 24 or x >= 36, c.box
        assert c.usable
    for i, p in enumerate(chosen):
        for q in chosen[i + 1:]:
            px, py, pw, ph = p.box
            qx, qy, qw, qh = q.box
            assert px + pw <= qx or qx + qw <= px or py + ph <= qy or qy + qh <= py
    snow = [c.snow for c in chosen]
    assert snow == sorted(snow, reverse=True)  # the snowiest first


def test_choose_auto_packs_windows_edge_to_edge():
    """The snowiest window sits off the grid of three that fit: still three patches."""
    rng = np.random.default_rng(3)
    a = analysis(rng, h=8, w=24)  # a 48x16 frame: three 16x16 windows fit exactly
    a.snow[:] = 0.02
    a.snow[:, 5:11] = 0.2  # full-res columns 10..21: the window at x=8 is the snowiest
    chosen, _ = choose_auto(a, (16, 16), 3, S, "snow_clips.x")
    assert sorted(c.box[0] for c in chosen) == [0, 16, 32]


def test_choose_auto_nothing_usable():
    rng = np.random.default_rng(2)
    a = analysis(rng, moving_cols=slice(0, 30))
    with pytest.raises(UserError, match=r"snow_clips\.x: no static 16x16 window with snow in \d+ candidates"):
        choose_auto(a, (16, 16), 2, S, "snow_clips.x")
