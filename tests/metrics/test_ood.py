"""The out-of-domain check of the shipped weights (issue 14's Done-when): real SUBVO frames the
model never trained on, as they are and re-palettised to other waters, with composited snow."""

from pathlib import Path

import numpy as np
import pytest

from marinesnow.metrics.harm import change_outside_snow
from marinesnow.metrics.ood import (
    summarize,
)
from marinesnow.metrics.ood_bars import BAR_STRENGTHS, bar_block, bar_free_rows, bar_rows, bar_sources
from marinesnow.models.weights import WEIGHTS_DIR

SUBVO = Path(__file__).resolve().parents[3] / "shared" / "data" / "subvo"
if not SUBVO.is_dir():
    SUBVO = Path("/work/shared/data/subvo")


def test_change_outside_snow_sees_a_colour_shift_and_ignores_the_snow():
    rng = np.random.default_rng(0)
    inp = rng.integers(0, 200, (40, 50, 3), dtype=np.uint8)
    snow = np.zeros((40, 50), bool)
    snow[10:20, 10:20] = True
    out = inp.copy()
    out[snow] = 255  # changes on snow do not count
    assert change_outside_snow(out, inp, snow) == {"psnr_off_snow": 100.0, "colour_shift": 0.0, "changed_off_snow": 0.0}
    shifted = (inp.astype(int) + [0, 0, 3]).astype(np.uint8)
    assert change_outside_snow(shifted, inp, snow)["colour_shift"] == pytest.approx(3.0)
    assert change_outside_snow(shifted, inp, snow)["changed_off_snow"] == 0.0  # 3 levels: within the snow's reach


def test_changed_off_snow_counts_the_pixels_changed_by_more_than_ten_levels():
    from marinesnow.metrics.harm import CHANGE_LEVELS

    rng = np.random.default_rng(2)
    inp = rng.integers(20, 200, (30, 40, 3), dtype=np.uint8)
    snow = rng.random((30, 40)) < 0.1
    out = inp.astype(int)
    blob = np.zeros((30, 40), bool)
    blob[3:5, 30:36] = True  # a darkened highlight: 12 pixels, one channel by 11 levels
    out[blob, 1] -= CHANGE_LEVELS + 1
    out[20:22, 2:5, 0] += CHANGE_LEVELS  # exactly the limit: not counted
    out[snow] = 0  # on the snow: not counted
    got = change_outside_snow(out.astype(np.uint8), inp, snow)["changed_off_snow"]
    assert got == pytest.approx((blob & ~snow).sum() / (~snow).sum())
    assert 0 < got < 0.02


def test_snow_free_items_are_clean_windows_spread_over_each_source():
    from marinesnow.metrics.ood import score_change, snow_free_items, summarize_change

    clip = np.arange(30)[:, None, None, None] * np.ones((1, 12, 16, 3), np.uint8)  # frame j is all j
    items = snow_free_items({"a": clip + 100, "b": clip[:8]}, per_source=3, frames=5, seed=4)
    assert [(i.source, i.index) for i in items] == [("a", 0), ("a", 1), ("a", 2), ("b", 0), ("b", 1), ("b", 2)]
    starts = [int(i.snowy[0, 0, 0, 0]) - 100 for i in items if i.source == "a"]
    assert starts[0] < 9 <= starts[1] < 18 <= starts[2] <= 25  # one window in each third of the 26 starts
    for it in items:
        assert it.snowy.shape == (5, 12, 16, 3) and not it.snow.any()
        assert np.array_equal(np.diff(it.snowy[:, 0, 0, 0].astype(int)), np.ones(4))  # consecutive frames
        assert np.array_equal(it.clean, it.snowy[2])
    rows = score_change(lambda w: w[len(w) // 2], items)  # the identity changes nothing
    assert summarize_change(rows) == {"items": 6, "mean_psnr_vs_input": 100.0, "min_psnr_vs_input": 100.0,
                                      "max_colour_shift": 0.0, "mean_changed": 0.0, "max_changed": 0.0}
    dimmed = summarize_change(score_change(lambda w: np.where(w[2] >= 100, w[2] - 11, w[2]).astype(np.uint8), items))
    assert dimmed["max_changed"] == 1.0 and dimmed["mean_changed"] == 0.5  # a's frames (>= 100) all, b's none


def test_the_oracle_restores_exactly_the_pixels_over_each_threshold():
    from marinesnow.metrics.groundtruth import psnr
    from marinesnow.metrics.ood import OodItem, oracle_gains

    rng = np.random.default_rng(1)
    clean = rng.integers(40, 200, (30, 40, 3), dtype=np.uint8)
    layer = np.zeros((30, 40, 3), np.int16)
    layer[:, :, :] = rng.integers(-3, 4, (30, 40, 3))  # the masks' noise
    layer[5:8, 5:8] = 50  # a flake
    layer[20:22, 30:33] = 15  # faint haze
    snowy = np.clip(clean + layer, 0, 255).astype(np.uint8)
    item = OodItem("x", 0, np.stack([snowy] * 3), clean, np.abs(layer).max(-1) > 10)
    row = oracle_gains([item], thresholds=(10, 30))[0]
    want30 = snowy.copy()
    want30[5:8, 5:8] = clean[5:8, 5:8]
    want10 = want30.copy()
    want10[20:22, 30:33] = clean[20:22, 30:33]
    base = psnr(snowy, clean)
    assert row["gain_over_30"] == pytest.approx(psnr(want30, clean) - base)
    assert row["gain_over_10"] == pytest.approx(psnr(want10, clean) - base)
    assert row["gain_over_10"] > row["gain_over_30"] > 0
    se = ((snowy.astype(float) - clean) ** 2).sum(-1)
    assert row["error_share_at_most_10"] == pytest.approx(se[np.abs(layer).max(-1) <= 10].sum() / se.sum())


#: the weights these bars hold for: the shipped ones (the sessions' candidates were tested here too
#: before one was shipped)
WEIGHTS = {"shipped": ("tiny", WEIGHTS_DIR)}


def _held_out_sources():
    return bar_sources(SUBVO)  # frames the recipe never trains on


@pytest.fixture(scope="module", params=list(WEIGHTS))
def weights(request):
    if not SUBVO.is_dir():
        pytest.skip("SUBVO frames (../shared/data/subvo) are not here")
    from marinesnow.models.checkpoint import load_model
    from marinesnow.models.weights import shipped_weights

    return request.param, load_model(shipped_weights(*WEIGHTS[request.param])).eval()


@pytest.fixture(scope="module")
def ood_rows(weights):
    return bar_rows(weights[1], _held_out_sources(), np.load(WEIGHTS_DIR / "ood_snow.npz")["masks"])


@pytest.fixture(scope="module")
def free_rows(weights):
    return bar_free_rows(weights[1], _held_out_sources())


def test_weights_do_no_harm_out_of_domain(ood_rows):
    assert {r["strength"] for r in ood_rows} == set(BAR_STRENGTHS)
    s = summarize(ood_rows)
    worst = min(ood_rows, key=lambda r: r["output_psnr"] - r["input_psnr"])
    assert worst["output_psnr"] >= worst["input_psnr"] - 0.05, worst  # never worse than the snowy input
    assert s["mean_colour_shift"] <= 2.0, s


def test_weights_leave_snow_free_frames_alone(weights, free_rows):
    from marinesnow.metrics.ood import SNOW_FREE_CHANGED_MAX, summarize_change

    _, model = weights
    rows = free_rows
    worst = max(rows, key=lambda r: r["changed_off_snow"])
    assert worst["changed_off_snow"] <= SNOW_FREE_CHANGED_MAX, worst
    assert summarize_change(rows)["max_colour_shift"] <= 0.5
    # the frame's edge mirrored out (the enhancer's default border) keeps the model's padding from
    # darkening pixels at the edge (the weights before these crossed the bar without it: 0.021 %)
    if weights[0] == "shipped":
        bare = bar_free_rows(model, _held_out_sources(), border=0)
        assert max(r["changed_off_snow"] for r in bare) >= worst["changed_off_snow"]


def test_weights_gain_2db_out_of_domain(ood_rows):
    assert summarize([r for r in ood_rows if r["strength"] == 1.0])["mean_psnr_gain_db"] >= 2.0


def _close(got, want, path="test_ood"):
    if isinstance(want, dict):
        assert set(got) == set(want), path
        for k in want:
            _close(got[k], want[k], f"{path}.{k}")
    elif isinstance(want, float):
        assert got == pytest.approx(want, rel=1e-3, abs=1e-6), path
    else:
        assert got == want, path


def test_the_weights_json_quotes_these_sets(weights, ood_rows, free_rows):
    """The report's weights section quotes the JSON's ``test_ood`` block (written by ``pretrain
    --rescore``): it must be what these weights give on these sets today."""
    import json

    if weights[0] != "shipped":
        pytest.skip("only the shipped weights have a JSON")
    info = json.loads((WEIGHTS_DIR / "tiny.json").read_text())
    _close(bar_block(ood_rows, free_rows), info["test_ood"])
