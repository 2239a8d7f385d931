"""The snow/scene split, the change outside snow, the recovered shares and the harm flag."""

import json

import numpy as np
import pytest

from marinesnow.metrics.features import FeatureOptions, keypoints_per_frame
from marinesnow.metrics.harm import GROW_PX, change_metrics, detect_snow, grow, harm_inputs, on_region, snow_removed, split_summary
from marinesnow.metrics.summary import _share
from marinesnow.report.summary import harm_flags, method_table


def test_on_region_and_detect_snow():
    region = np.zeros((10, 10), bool)
    region[2:4, 5:7] = True
    assert on_region(np.array([[5.2, 2.9], [0.0, 0.0], [6.4, 3.4]]), region).tolist() == [True, False, True]
    img = np.full((40, 40, 3), 60, np.uint8)
    img[20:22, 10:12] = 200  # a flake
    snow = detect_snow(img)
    assert snow[20, 10] and snow[18, 10] and not snow[5, 30]


def test_grow_is_a_chebyshev_dilation():
    rng = np.random.default_rng(3)
    region = rng.random((30, 40)) > 0.97
    ys, xs = np.nonzero(region)
    yy, xx = np.mgrid[:30, :40]
    slow = np.zeros_like(region)
    for y, x in zip(ys, xs):
        slow |= (np.abs(yy - y) <= 2) & (np.abs(xx - x) <= 2)
    assert np.array_equal(grow(region, 2), slow)


def test_rendered_snow_splits_on_alpha_and_measures_change_off_the_grown_region(tmp_path):
    """The codec's fringe around a flake (a pixel or two past alpha > 0.02) is the flake's: a
    remover that takes it away changes nothing off the snow; a change farther out still counts."""
    alpha = np.zeros((3, 40, 40), np.uint8)
    alpha[:, 20:22, 10:12] = 255  # one flake, 2x2 px
    np.savez(tmp_path / "snow.npz", alpha=alpha)
    inp = np.full((40, 40, 3), 60, np.uint8)
    inp[19:23, 9:13] = 120  # flake plus a 1-px fringe (as H.264 smears it)
    out = np.full_like(inp, 60)  # the remover took flake and fringe away
    regions, inputs, change = harm_inputs([out], [1], 25, snow=tmp_path / "snow.npz")
    assert inputs is None and regions[0].sum() == 4 and np.array_equal(change[0], grow(regions[0]))
    assert change_metrics([out], [inp], change)["changed_off_snow"] == 0.0
    assert change_metrics([out], [inp], regions)["changed_off_snow"] == 12 / (1600 - 4)  # the fringe, ungrown
    far = out.copy()
    far[20, 10 + 2 + GROW_PX] = 0  # just past the grown region
    assert change_metrics([far], [inp], change)["changed_off_snow"] > 0
    # detected regions (no renderer layer) are grown once, by the detection itself
    det, _, det_change = harm_inputs([inp], [1], 25)
    assert det[0] is det_change[0] and det[0][20, 10]


def test_keypoints_split_adds_up():
    rng = np.random.default_rng(0)
    base = (rng.random((120, 160, 3)) * 255).astype(np.uint8)
    frames = [base, np.roll(base, 2, axis=1)]
    region = np.zeros((120, 160), bool)
    region[:, :80] = True
    rows = keypoints_per_frame(frames, FeatureOptions(), None, [region, region])
    for r in rows:
        assert r["keypoints_snow"] + r["keypoints_scene"] == r["keypoints"]
    assert rows[1]["inliers_snow"] + rows[1]["inliers_scene"] == rows[1]["matches_inlier"]
    s = split_summary(rows)
    assert set(s) >= {"keypoints_snow_per_frame", "matches_inlier_scene_per_pair"}


def test_change_metrics_and_shares():
    inp = np.full((8, 8, 3), 100, np.uint8)
    region = np.zeros((8, 8), bool)
    assert change_metrics([inp], [inp], [region]) == {"psnr_off_snow_vs_input": 100.0, "colour_shift_off_snow": 0.0,
                                                      "changed_off_snow": 0.0}
    assert change_metrics([inp + 3], [inp], [region])["colour_shift_off_snow"] == 3.0
    spot = inp.copy()
    spot[0, :2] = 80  # 2 of 64 pixels darkened by 20 levels, in one frame of two
    assert change_metrics([spot, inp], [inp, inp], [region, region])["changed_off_snow"] == 1 / 64
    assert _share(150, 100, 200) == 0.5 and _share(90, 100, 200) == -0.1 and _share(1, 1, 1) is None


def test_report_flags_a_method_that_changes_the_scene():
    rows = [{"sequence": "s", "method": "none", "psnr_off_snow_vs_input": 100.0, "colour_shift_off_snow": 0.0},
            {"sequence": "s", "method": "clean", "psnr_off_snow_vs_input": 34.0, "colour_shift_off_snow": 1.0},
            {"sequence": "s", "method": "good", "psnr_off_snow_vs_input": 45.0, "colour_shift_off_snow": 0.3},
            {"sequence": "s", "method": "tint", "psnr_off_snow_vs_input": 30.0, "colour_shift_off_snow": 6.0}]
    flags = harm_flags(method_table(json.loads(json.dumps(rows))), ["good", "tint"])
    assert len(flags) == 1 and flags[0][0].startswith("tint changes the scene")
    # blobs on the scene: PSNR and mean colour stay within their bars, the changed share does not
    blobs = [dict(r, changed_off_snow=c) for r, c in zip(rows, [0.0, 2e-4, 5e-4, 0.0])]
    blobs.append({"sequence": "s", "method": "blobs", "psnr_off_snow_vs_input": 48.0, "colour_shift_off_snow": 0.1,
                  "changed_off_snow": 4e-3})
    flags = harm_flags(method_table(json.loads(json.dumps(blobs))), ["good", "blobs"])
    assert [f[0].split()[0] for f in flags] == ["blobs"] and "0.400% of its pixels" in flags[0][0]


def test_both_ceilings_give_shares_and_are_never_a_method(tmp_path):
    """The clean twin as rendered and as delivered: each gives its own recovered share, both sort
    last, and neither is a method the verdicts or the chart speak of."""
    from marinesnow.metrics.summary import summary_table
    from marinesnow.report.summary import verdicts

    inliers = {"none": 100.0, "model": 104.0, "clean": 140.0, "clean_delivered": 110.0}
    files = []
    for method, v in inliers.items():
        f = tmp_path / method / "s" / "metrics.json"
        f.parent.mkdir(parents=True)
        f.write_text(json.dumps({"sequence": "s", "method": method,
                                 "metrics": {"matches_inlier_per_pair": v, "dense_points": 10 * v}}))
        files.append(f)
    df = summary_table(files).set_index("method")
    assert list(df.index) == ["none", "model", "clean", "clean_delivered"]
    assert df.loc["model", "matches_inlier_per_pair_recovered"] == 0.1
    assert abs(df.loc["model", "matches_inlier_per_pair_recovered_delivered"] - 0.4) < 1e-12
    assert df.loc["clean_delivered", "matches_inlier_per_pair_recovered_delivered"] == 1.0
    rows = json.loads(df.reset_index().to_json(orient="records"))
    said = " ".join(t for t, _ in verdicts(method_table(rows), {"model": "model"}))
    assert "model (ours)" in said and "Best for tracking: model" in said and "clean" not in said
    # without a delivered twin: no such column, the rendered one's always
    df = summary_table([f for f in files if "clean_delivered" not in str(f)])
    assert "matches_inlier_per_pair_recovered" in df and "matches_inlier_per_pair_recovered_delivered" not in df


def test_snow_removed_is_the_share_of_the_snow_light_taken_away():
    """Against a per-pixel loop on random frames; 0 for the input, 1 for the clean twin, ½ for
    half the snow's light, and frames with no twin or no snow left out."""
    rng = np.random.default_rng(5)
    cleans = [rng.integers(0, 150, (24, 32, 3), dtype=np.uint8) for _ in range(3)]
    regions = [rng.random((24, 32)) > 0.9 for _ in range(3)]
    snow = [np.where(r[..., None], rng.integers(20, 100, (24, 32, 3)), 0) for r in regions]
    inputs = [(c + s).astype(np.uint8) for c, s in zip(cleans, snow)]
    outs = [np.clip(i.astype(int) - rng.integers(-10, 60, i.shape), 0, 255).astype(np.uint8) for i in inputs]
    took = added = 0.0
    for out, inp, ref, reg in zip(outs, inputs, cleans, regions):
        for y, x in zip(*np.nonzero(reg)):
            for c in range(3):
                took += int(inp[y, x, c]) - int(out[y, x, c])
                added += int(inp[y, x, c]) - int(ref[y, x, c])
    assert snow_removed(outs, inputs, cleans, regions) == pytest.approx(took / added, rel=1e-12)
    assert snow_removed(inputs, inputs, cleans, regions) == 0.0
    assert snow_removed(cleans, inputs, cleans, regions) == 1.0
    half = [(c + s // 2).astype(np.uint8) for c, s in zip(cleans, snow)]
    assert snow_removed(half, inputs, cleans, regions) == pytest.approx(0.5, abs=0.01)
    # a frame without its twin or without snow counts for nothing; no snow anywhere: None
    assert snow_removed(cleans, inputs, [cleans[0], None, cleans[2]], [regions[0], regions[1], regions[2] & False]) == 1.0
    assert snow_removed(cleans, inputs, cleans, [r & False for r in regions]) is None
