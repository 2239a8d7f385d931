"""The whole embedded demo, as `make report` runs it, in a temporary copy of the workflow.

One end-to-end run of `snakemake -j2 results/report.html` on config/config.yaml: render the
demo footage, cut the clips, build the pseudo-ground-truth dataset, train the tiny model,
enhance and measure the evaluation sequences, write the report. Slow (minutes) on purpose:
it is the check that the README's first command works.
"""

from __future__ import annotations

import json
import re

import pytest
from workflow_util import copy_workflow, planned_jobs, snakemake

from marinesnow.report.summary import HARM_CHANGED_SHARE, harm_flags, method_table

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    work = copy_workflow(tmp_path_factory.mktemp("demo") / "repo")
    snakemake(work, "-j2", "results/report.html", timeout=3600)
    return work


def test_demo_report_has_every_stage(demo):
    page = (demo / "results" / "report.html").read_text()
    for anchor in ("summary", "clips", "dataset", "train", "enhance", "metrics", "provenance"):
        assert f'id="{anchor}"' in page, f"section {anchor} missing"
    images = re.findall(r'<img src="([^"]*)"', page)
    assert len(images) >= 20 and all(src.startswith("data:image/png;base64,") for src in images)
    summary = json.loads((demo / "results" / "metrics" / "summary.json").read_text())
    assert summary  # one row per method x sequence


def _rows(demo) -> dict:
    summary = json.loads((demo / "results" / "metrics" / "summary.json").read_text())
    return {(r["sequence"], r["method"]): r for r in summary["rows"]}


def test_demo_snow_hurts_slam_and_the_model_does_no_harm(demo):
    """Issue 13: on eval_heavy the snow costs the clean twin >= 25 % of its dense points and >= 15 %
    of its inliers (and >= 25 % of the dense points of the clean twin as delivered, whose lead on
    inliers is smaller: most of the lossless twin's is the codec's). Issue 14's harm bars: our model
    keeps the scene (colour shift <= 2 grey levels), is not flagged by the report, changes no more
    than 0.1 % of its pixels off the snow by more than 10 grey levels on either sequence, is not
    less stable than its input, loses no more than 3 % of eval_heavy's scene inliers and no SLAM figure by more than 3 % on
    eval_light."""
    rows = _rows(demo)
    none, clean = rows[("eval_heavy", "none")], rows[("eval_heavy", "clean")]
    assert clean["dense_points"] >= 1.25 * none["dense_points"]
    assert clean["matches_inlier_per_pair"] >= 1.15 * none["matches_inlier_per_pair"]
    # the clean twin through the input's own H.264: the snow itself (not the codec) costs dense
    # points and inliers, and the lossless twin's lead on inliers is mostly the codec's
    delivered = rows[("eval_heavy", "clean_delivered")]
    assert delivered["dense_points"] >= 1.25 * none["dense_points"]
    assert none["matches_inlier_per_pair"] < delivered["matches_inlier_per_pair"] < clean["matches_inlier_per_pair"]
    # on the renderer's snow layer the input keeps all of the snow's light and the twin none of it
    assert none["snow_removed"] == 0.0 and clean["snow_removed"] == 1.0
    for seq in ("eval_heavy", "eval_light"):
        base, ours = rows[(seq, "none")], rows[(seq, "bvimamba")]
        assert ours["colour_shift_off_snow"] <= 2.0, seq
        assert ours["warp_error"] <= 1.02 * base["warp_error"], seq
    # the absolute 0.1 % (measured 0.050 % on eval_light; eval_heavy's has its own test below)
    assert rows[("eval_light", "bvimamba")]["changed_off_snow"] <= HARM_CHANGED_SHARE
    # and the report does not flag the model (its bar: the clean twin's own share, at least 0.1 %)
    summary = json.loads((demo / "results" / "metrics" / "summary.json").read_text())
    assert harm_flags(method_table(summary["rows"]), ["bvimamba"]) == []
    # the scene's own inliers (off the renderer's snow layer) within 3 % (measured 0.9994x); issue
    # 14's "all inliers >= none" is the strict xfail below
    heavy, ours = rows[("eval_heavy", "none")], rows[("eval_heavy", "bvimamba")]
    assert ours["matches_inlier_scene_per_pair"] >= 0.97 * heavy["matches_inlier_scene_per_pair"]
    for key in ("dense_points", "matches_inlier_per_pair", "sfm_registered"):
        assert rows[("eval_light", "bvimamba")][key] >= 0.97 * rows[("eval_light", "none")][key], key


@pytest.mark.xfail(strict=True, reason=(
    "issue 14's bar, open: the shipped weights fine-tuned by the demo (trained at gate floor 0.5, "
    "shipped at 0.9) get 100.6 inliers per pair on eval_heavy against 101.7 for no enhancement "
    "(measured 2026-12-25, 3 frames; fine-tuned at floor 0.9, 99.1 on the same render); scene "
    "inliers 86.5 vs 86.5, and a remover that pastes the clean twin into the renderer's snow "
    "region gets 101.1 on an earlier render (bench/bench_slam_ceiling.py)"))
def test_demo_model_keeps_every_inlier_on_eval_heavy(demo):
    rows = _rows(demo)
    assert rows[("eval_heavy", "bvimamba")]["matches_inlier_per_pair"] >= rows[("eval_heavy", "none")][
        "matches_inlier_per_pair"]


def test_demo_model_changes_at_most_a_thousandth_off_the_snow_on_eval_heavy(demo):
    """Issue 14's absolute harm bar (measured 0.055 %; fine-tuned at floor 0.9, 0.092 %; the weights
    before the bounded alignment, 0.24 %)."""
    assert _rows(demo)[("eval_heavy", "bvimamba")]["changed_off_snow"] <= HARM_CHANGED_SHARE


def test_demo_report_answers_at_a_glance_in_chromium(demo, chromium):
    from marinesnow.report.browser import check_page

    page = demo / "results" / "report.html"
    html = page.read_text()
    top = html[:html.index('id="metrics"')]
    assert 'id="summary"' in top and "Does it help SLAM?" in top and "dense points (Table I)" in top
    assert "bvimamba (ours)" in top and ("Best for mapping" in top or "For mapping" in top)
    prov = html[html.index('id="provenance"'):]
    for rule in ("simulate", "clips", "masks", "manifest", "train", "enhance", "metrics"):
        assert f'<td class="l">{rule}</td>' in prov, f"no runtime for rule {rule}"
    shot = demo / "results" / "report.png"
    result = check_page(page, shot, chromium=chromium)
    assert result.problems == [], result.problems
    assert result.images >= 40 and shot.stat().st_size > 100_000


def test_demo_model_tiled_is_untiled_but_for_a_few_grey_levels(demo, one_torch_thread):
    """The trained model, tile by tile with the tile and overlap that larger frames get (the
    schema's defaults; the demo's 640x360 frames are one tile), on a real 640x360 window (larger
    than one such tile): no visible seam. Not exact: the 2-D selective scan runs along flattened
    rows, so each token's state depends on the whole tile's width, and a wider overlap does not
    close the gap. Measured at the schema's 448/192: the shipped weights fine-tuned by the demo
    differ by at most 0.80 grey levels (0.87 and 0.66 at overlap 256 and 320), 0.0012 levels on
    average, 0.0085 % of the values by more than half a level; the shipped weights as they are
    2.03, 0.0019 and 0.068 %. So: at most 4 grey levels anywhere, 1e-4 (0.013 levels) on average,
    and 0.5 % of the values over half a level (what rounds to another 8-bit value), on a model
    that does change the frame (a closed gate passed the old 1e-4 bar trivially: out = input)."""
    import torch
    import yaml

    from marinesnow.clips import video
    from marinesnow.enhance import tiling
    from marinesnow.enhance.registry import method_settings
    from marinesnow.models.checkpoint import load_model

    assert yaml.safe_load((demo / "config" / "config.yaml").read_text())["enhance"]["methods"]["bvimamba"]["tile"] >= 640
    spec = method_settings("bvimamba", {"kind": "model"})  # the schema's tile and overlap
    model = load_model(demo / "results" / "train" / "model.pt").eval()
    frames = video.read_video(demo / "results" / "clips" / "eval" / "eval_heavy.mkv")[:model.num_frames]
    x = torch.from_numpy(frames).permute(0, 3, 1, 2).float() / 127.5 - 1
    assert x.shape[-1] > spec["tile"]
    with torch.inference_mode():
        full = model(x[None])[0]
        tiled = tiling.tiled_apply(model, x, spec["tile"], spec["overlap"], 1)
    level = 1 / 127.5  # one grey level in the model's [-1, 1] units
    assert (full - x[len(x) // 2]).abs().max().item() > 10 * level  # the gate is open somewhere
    diff = (tiled - full).abs()
    assert diff.max().item() <= 4 * level and diff.mean().item() <= 1e-4
    assert (diff > level / 2).float().mean().item() <= 0.005


def test_demo_second_run_does_nothing(demo):
    assert planned_jobs(demo) == {}
