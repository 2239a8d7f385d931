"""The metrics rules in the real workflow: a rendered recording with ground truth, two methods, one table."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from workflow_util import copy_workflow, planned_jobs, snakemake, write_config

from marinesnow.metrics import synthetic
from marinesnow.report import ReportContext
from marinesnow.report import metrics as report_metrics


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("mwf")
    rec = synthetic.write_recording(root / "rec", 24, 320, 180, fps=10)
    config = {
        "recordings": {"syn": {"path": str(rec["video"])}},
        "eval_sequences": {"syn": {"recording": "syn", "start": 0.4, "end": 2.4}},
        "clips": {"preview": False},
        "enhance": {"methods": {"none": {}, "median_spatial": {"k": 3}}, "preview": False, "stills": 0},
        "metrics": {"sfm": {"stride": 2}, "dense": {"backend": "cpu"}},
    }
    return copy_workflow(root / "repo", config)


@pytest.mark.slow  # a whole-workflow run: make test-all
def test_metrics_rules_build_one_table_with_ground_truth(workdir):
    snakemake(workdir, "-j2", "results/metrics/summary.json")
    table = json.loads((workdir / "results/metrics/summary.json").read_text())
    rows = {r["method"]: r for r in table["rows"]}
    # the two methods and the clean twin, measured like a method (the ceiling)
    assert set(rows) == {"none", "median_spatial", "clean"} and table["n_rows"] == 3
    none = rows["none"]
    assert none["frames"] == 20 and none["sfm_images"] == 10
    assert none["sfm_registered_fraction"] >= 0.9 and none["dense_points"] > 5000
    assert none["dense_points_vs_none"] == pytest.approx(1.0)
    # Ground truth was found beside the recording and cut to the clip (it starts at frame 4).
    assert 15 < none["psnr"] < 60 and 0.5 < none["ssim"] < 1
    assert none["ate_unit"] == "m" and none["ate_rmse"] < 0.01
    assert none["dense_within_depth_tol"] > 0.8
    m = json.loads((workdir / "results/metrics/none/syn/metrics.json").read_text())
    assert m["first_frame"] == 4 and m["sfm_frames"][0] == 4
    assert set(m["timings_s"]) == {"decode", "features", "sfm", "dense", "groundtruth", "total"}
    frames = (workdir / "results/metrics/none/syn/frames.csv").read_text().splitlines()
    assert frames[0] == "frame,keypoints,matches_raw,matches_inlier,psnr,ssim" and len(frames) == 21
    assert frames[1].startswith("4,")
    assert (workdir / "results/logs/metrics/none/syn.log").exists()

    html = report_metrics.render([str(workdir / "results/metrics/summary.json"),
                                  str(workdir / "results/metrics/none/syn/frames.csv"),
                                  str(workdir / "results/metrics/median_spatial/syn/frames.csv")],
                                 ReportContext(config={}))
    assert "median_spatial" in html and html.count("data:image/png;base64,") == 2
    assert "Against ground truth" in html and "SIFT" in html


@pytest.mark.slow  # a whole-workflow run: make test-all
def test_a_metrics_setting_reruns_only_the_metrics(workdir):
    import yaml

    cfg_path = workdir / "config" / "config.yaml"
    original = cfg_path.read_text()
    assert planned_jobs(workdir, "results/metrics/summary.json") == {}
    cfg = yaml.safe_load(original)
    cfg["metrics"]["dense"]["voxel"] = 0.008
    try:
        write_config(workdir, cfg)
        assert planned_jobs(workdir, "results/metrics/summary.json") == {"metrics": 3, "metrics_summary": 1}
    finally:
        cfg_path.write_text(original)


def test_a_bad_metrics_key_is_one_line(workdir):
    import yaml

    cfg_path = workdir / "config" / "config.yaml"
    original = cfg_path.read_text()
    cfg = yaml.safe_load(original)
    cfg["metrics"].setdefault("features", {})["detector"] = "surf"
    try:
        write_config(workdir, cfg)
        r = snakemake(workdir, "-n", "results/metrics/summary.json", check=False)
        assert r.returncode != 0 and "metrics.features.detector" in r.stdout + r.stderr
    finally:
        cfg_path.write_text(original)


@pytest.mark.slow  # a whole-workflow run: make test-all
def test_the_report_answers_at_a_glance_and_opens_cleanly_in_chromium(workdir, chromium):
    from marinesnow.report.browser import check_page

    snakemake(workdir, "-j2", "results/report.html")
    page = workdir / "results" / "report.html"
    html = page.read_text()
    # the answer comes first: the Table I analogue, per method, before the per-sequence details
    assert html.index('id="summary"') < html.index('id="metrics"') < html.index('id="provenance"')
    assert "dense points (Table I)" in html and "median_spatial:" in html
    # provenance: the time of every rule that ran, from Snakemake's benchmark files
    prov = html[html.index('id="provenance"'):]
    for rule in ("clips", "enhance", "metrics", "metrics_summary"):
        assert f'<td class="l">{rule}</td>' in prov
    shot = workdir / "results" / "report.png"
    result = check_page(page, shot, chromium=chromium)
    assert result.problems == [], result.problems
    assert result.images >= 6  # summary chart, bars, 1 per-frame plot, 2 clouds, stills, clips
    assert shot.stat().st_size > 10_000
