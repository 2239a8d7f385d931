"""A metrics job's per-frame loops on its threads (metrics/pool.py): results in order, a bounded
look-ahead, errors where they belong, and the same figures as on one thread for every loop that
uses it (SIFT with its matching, the change outside snow, PSNR/SSIM, the dense depth maps)."""

from __future__ import annotations

import random
import threading
import time

import cv2
import numpy as np
import pytest

from marinesnow.metrics import dense, features, synthetic
from marinesnow.metrics import evaluate as ev
from marinesnow.metrics.harm import change_metrics
from marinesnow.metrics.pool import opencv_threads, ordered_map


def test_results_come_in_order_whatever_finishes_first():
    rng = random.Random(0)
    delays = [rng.uniform(0, 0.01) for _ in range(40)]

    def slow_square(i):
        time.sleep(delays[i])
        return i * i, threading.current_thread().name

    got = list(ordered_map(slow_square, range(40), 3))
    assert [v for v, _ in got] == [i * i for i in range(40)]
    assert all(name.startswith("metrics") for _, name in got) and len({n for _, n in got}) > 1


def test_one_thread_is_the_plain_map_in_the_calling_thread():
    me = threading.current_thread().name
    assert list(ordered_map(lambda i: (i + 1, threading.current_thread().name), range(5), 1)) == [(i + 1, me) for i in range(5)]


def test_a_generator_is_read_only_a_few_items_ahead():
    pulled = []

    def frames():
        for i in range(100):
            pulled.append(i)
            yield i

    it = ordered_map(lambda i: i, frames(), 2)
    assert next(it) == 0
    assert len(pulled) <= 2 * 2 + 1  # not the whole source: frames are held a few at a time
    assert list(it) == list(range(1, 100))


def test_an_error_is_raised_at_its_item_and_stops_the_map():
    def fail_at_7(i):
        if i == 7:
            raise ValueError("item 7")
        return i

    it = ordered_map(fail_at_7, range(50), 2)
    assert [next(it) for _ in range(7)] == list(range(7))
    with pytest.raises(ValueError, match="item 7"):
        next(it)


def test_opencv_threads_is_restored():
    cv2.setNumThreads(3)
    with opencv_threads(1):
        assert cv2.getNumThreads() == 1
    assert cv2.getNumThreads() == 3
    cv2.setNumThreads(2)


@pytest.fixture(scope="module")
def rendered():
    images, depths, poses, K = synthetic.render_sequence(8, 320, 180, step=0.06)
    snowy = synthetic.add_snow(images, K, density=1.0, seed=1)
    return images, snowy, depths, poses, K


def test_keypoints_and_matches_do_not_depend_on_the_threads(rendered):
    images, snowy, _, _, K = rendered
    regions = [np.abs(s.astype(int) - i).max(-1) > 10 for s, i in zip(snowy, images)]
    one = features.keypoints_per_frame(iter(snowy), features.FeatureOptions(), K, regions, threads=1)
    two = features.keypoints_per_frame(iter(snowy), features.FeatureOptions(), K, regions, threads=2)
    assert one == two and sum(r["keypoints"] for r in one) > 500 and one[1]["matches_inlier"] > 0


def test_change_and_pixel_scores_do_not_depend_on_the_threads(rendered):
    images, snowy, _, _, _ = rendered
    rng = np.random.default_rng(3)
    out = [np.clip(s.astype(int) + rng.integers(-12, 13, s.shape), 0, 255).astype(np.uint8) for s in snowy]
    regions = [np.abs(s.astype(int) - i).max(-1) > 10 for s, i in zip(snowy, images)]
    assert change_metrics(out, snowy, regions, 1) == change_metrics(out, snowy, regions, 3)
    assert change_metrics(out, snowy, regions, 1)["changed_off_snow"] > 0


def test_the_dense_maps_do_not_depend_on_the_threads(rendered):
    images, _, depths, poses, K = rendered
    n = len(images)
    ranges = {i: (float(depths[i].min()) / 1.3, float(depths[i].max()) * 1.3) for i in range(n)}
    args = ({i: images[i] for i in range(n)}, {i: K for i in range(n)}, {i: poses[i] for i in range(n)}, ranges,
            dense.DenseOptions())
    ticks = []
    one = dense.depth_maps(*args, threads=1)
    two = dense.depth_maps(*args, progress=ticks.append, threads=2)
    assert list(one) == list(two) == list(range(n)) and ticks == [1] * n
    for f in one:
        assert np.array_equal(one[f][0], two[f][0]) and (one[f][0] > 0).mean() > 0.3


def test_the_ground_truth_scores_do_not_depend_on_the_threads(rendered):
    images, snowy, _, _, _ = rendered
    gt = ev.GroundTruth(clean={f: images[f] for f in range(len(images))})

    class NoReconstruction:
        registered: list = []

    one, pf1 = ev._ground_truth_metrics(snowy, list(range(len(snowy))), NoReconstruction(), np.zeros((0, 3)), gt,
                                        ev.GroundTruthOptions(), threads=1)
    two, pf2 = ev._ground_truth_metrics(snowy, list(range(len(snowy))), NoReconstruction(), np.zeros((0, 3)), gt,
                                        ev.GroundTruthOptions(), threads=2)
    assert pf1 == pf2 and list(pf1) == list(range(len(snowy))) and one == two and 10 < one["psnr"] < 60
