"""The report's pieces against direct computations, and the page check against broken pages."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from marinesnow.report import ReportContext, summary
from marinesnow.report.browser import check_page
from marinesnow.report.layout import smooth, table
from marinesnow.report.metrics import render_cloud
from marinesnow.report.provenance import rule_runtimes


def _rows(rng, methods=("none", "ours", "filter"), sequences=("s1", "s2", "s3")):
    rows = []
    for s in sequences:
        for m in methods:
            r = {"sequence": s, "method": m}
            for key, *_ in summary.COLUMNS:
                r[key] = float(rng.uniform(1, 1000))
            rows.append(r)
    rows[4]["dense_points"] = None  # a measurement that failed
    return rows


def test_method_table_is_the_mean_over_sequences_and_the_ratio_of_means():
    rng = np.random.default_rng(0)
    rows = _rows(rng)
    tab = summary.method_table(rows)
    for m in ("none", "ours", "filter"):
        for key, *_ in summary.COLUMNS:
            vals = [r[key] for r in rows if r["method"] == m and r[key] is not None]
            assert tab[m][key] == pytest.approx(sum(vals) / len(vals))
        for key, *_ in summary.RATIOS:
            num = den = 0.0
            for r in rows:
                base = next(b for b in rows if b["method"] == "none" and b["sequence"] == r["sequence"])
                if r["method"] == m and r[key] is not None and base[key] is not None:
                    num, den = num + r[key], den + base[key]
            assert tab[m][f"ratio_{key}"] == pytest.approx(num / den)
    assert tab["none"]["ratio_dense_points"] == pytest.approx(1.0)


def test_verdicts_name_the_best_method_or_say_that_none_helps():
    rows = []
    for s, (n, o, f) in {"a": (100, 130, 90), "b": (200, 220, 150)}.items():
        for m, d, inl in (("none", n, 50), ("ours", o, 40), ("filter", f, 45)):
            rows.append({"sequence": s, "method": m, "dense_points": d, "matches_inlier_per_pair": inl,
                         "keypoints_per_frame": 10.0})
    said = summary.verdicts(summary.method_table(rows), {"ours": "model"})
    texts = [t for t, _ in said]
    assert texts[0].startswith("Best for mapping: ours, +16.7%")  # (130+220)/(100+200)
    assert said[0][1] is True
    assert texts[1].startswith("For tracking, no method beats no enhancement") and said[1][1] is False
    assert texts[2].startswith("ours (ours):")  # the learned model before the filters
    # the share of the snow's light taken away, where the metrics have it (a mean over sequences)
    assert "snow's light" not in texts[2]
    for r, sr in zip(rows, [0.0, 0.02, 0.5, 0.0, 0.06, 0.7]):
        r["snow_removed"] = sr
    texts = [t for t, _ in summary.verdicts(summary.method_table(rows), {"ours": "model"})]
    assert texts[2].endswith("; it takes away 4% of the snow's light (the clean twin: 100%).")
    assert "takes away 60% of the snow's light" in texts[3]
    html = summary.render([], ReportContext(config={}))
    assert "No metrics yet" in html


def test_summary_marks_the_best_cell_and_not_ties(tmp_path):
    import json

    rows = [{"sequence": "s", "method": m, "dense_points": d, "sfm_registered_fraction": 1.0,
             "matches_inlier_per_pair": 5, "keypoints_per_frame": 9, "ate_rmse": a, "ate_unit": "m"}
            for m, d, a in (("none", 10, 0.3), ("ours", 20, 0.1))]
    path = tmp_path / "summary.json"
    path.write_text(json.dumps({"rows": rows}))
    html = summary.render([str(path)], ReportContext(config={"enhance": {"methods": {"ours": {"kind": "model"}}}}))
    assert '<td class="best">20</td>' in html and '<td class="best">0.1</td>' in html
    assert '<td class="best">100%</td>' not in html  # a tie is nobody's best
    assert "ATE RMSE (m)" in html and "ours (ours)" in html


def test_table_marks_cells_and_escapes():
    html = table(["a", "b"], [["<x>", 1], ["y", 2]], best={(1, 1)})
    assert "&lt;x&gt;" in html and '<td class="best">2</td>' in html and html.count("best") == 1


def test_smooth_is_a_centred_window_mean_that_skips_nans():
    rng = np.random.default_rng(1)
    v = rng.normal(size=57)
    v[[3, 10, 11, 40]] = np.nan
    for k in (1, 2, 5, 8):
        got = smooth(v, k)
        lo_off = (k - 1) // 2 if k % 2 else k // 2  # numpy's "same" centring
        for i in range(len(v)):
            window = v[max(0, i - lo_off): i - lo_off + k] if k > 1 else v[i:i + 1]
            window = window[np.isfinite(window)]
            want = window.mean() if window.size else np.nan
            assert (math.isnan(got[i]) and math.isnan(want)) or got[i] == pytest.approx(want)


def test_render_cloud_shows_a_plane_whatever_its_pose():
    rng = np.random.default_rng(2)
    uv = rng.uniform(-1, 1, size=(40000, 2))
    pts = np.c_[uv * [2.0, 1.2], rng.normal(scale=0.01, size=len(uv))]
    cols = np.zeros((len(uv), 3), np.uint8)
    cols[uv[:, 0] > 0] = (255, 0, 0)
    cols[uv[:, 0] <= 0] = (0, 0, 255)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    image = render_cloud(pts @ q.T + [5, -3, 2], cols, size=(200, 120))
    filled = (image != 24).any(axis=2)
    assert filled.mean() > 0.6  # the plane fills the frame (framed on its 1st-99th percentiles)
    red = (image[..., 0] == 255) & (image[..., 2] == 0)
    blue = (image[..., 2] == 255) & (image[..., 0] == 0)
    assert red.sum() > 0.25 * filled.sum() and blue.sum() > 0.25 * filled.sum()
    # the two halves stay apart: each colour occupies one side of the picture
    xs_r, xs_b = np.nonzero(red)[1].mean(), np.nonzero(blue)[1].mean()
    ys_r, ys_b = np.nonzero(red)[0].mean(), np.nonzero(blue)[0].mean()
    assert max(abs(xs_r - xs_b) / 200, abs(ys_r - ys_b) / 120) > 0.3
    assert (render_cloud(np.zeros((0, 3)), np.zeros((0, 3), np.uint8)) == 24).all()


def test_rule_runtimes_sum_jobs_per_rule(tmp_path):
    head = "s\th:m:s\tmax_rss\tmax_vms\tmax_uss\tmax_pss\tio_in\tio_out\tmean_load\tcpu_time\n"
    files = {"enhance/a/s1.tsv": (12.5, 300.0, 20.0), "enhance/b/s1.tsv": (7.5, 500.0, 6.0),
             "train.tsv": (100.0, 900.0, 190.0), "clips/eval/e.tsv": (1.0, "NA", 0.5)}
    for rel, (s, rss, cpu) in files.items():
        f = tmp_path / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(head + f"{s}\t0:00:00\t{rss}\t0\t0\t0\t0\t0\t0\t{cpu}\n")
    got = {r["rule"]: r for r in rule_runtimes(tmp_path)}
    assert list(got) == ["train", "enhance", "clips"]  # longest first
    assert got["enhance"] == {"rule": "enhance", "jobs": 2, "wall_s": 20.0, "max_wall_s": 12.5,
                              "cpu_s": 26.0, "max_rss_mb": 500.0}
    assert got["clips"]["max_rss_mb"] == 0.0 and got["train"]["jobs"] == 1
    assert rule_runtimes(tmp_path / "absent") == []


def _png_uri(tmp_path):
    from marinesnow.report.layout import png_data_uri

    return png_data_uri(np.full((8, 8, 3), 200, np.uint8))


def test_page_check_finds_what_is_broken(tmp_path, chromium):
    good = _png_uri(tmp_path)
    page = tmp_path / "bad.html"
    page.write_text(f'<html><body><img src="{good}" alt="ok"><img src="missing.png" alt="gone">'
                    '<script>console.error("boom")</script><div style="width:3000px">wide</div></body></html>')
    result = check_page(page, chromium=chromium)
    assert result.images == 2 and result.missing_images == ["gone"]
    assert "boom" in result.console_errors and result.failed_requests
    assert result.overflow_px > 1000 and len(result.problems) >= 3


def test_page_check_passes_a_clean_page_and_saves_a_screenshot(tmp_path, chromium):
    page = tmp_path / "good.html"
    page.write_text(f'<html><body><h1>fine</h1><img src="{_png_uri(tmp_path)}" alt="ok"></body></html>')
    shot = tmp_path / "shot.png"
    result = check_page(page, shot, width=800, chromium=chromium)
    assert result.problems == [] and result.images == 1
    image = cv2.imread(str(shot))
    assert image is not None and image.shape[1] == 800


def test_the_training_section_reads_its_log_without_torch():
    import subprocess
    import sys

    code = ("import sys, marinesnow.report.train, marinesnow.train.log; "
            "sys.exit('torch' in sys.modules)")
    assert subprocess.run([sys.executable, "-c", code], timeout=120).returncode == 0


def test_the_training_section_flags_a_diverged_alignment(tmp_path):
    import json

    from marinesnow.report import train as train_section

    def page(level0_px):
        stats = {name: {"mean_abs_offset_px": px, "open_taps": 0.5, "diverged": px > 50}
                 for name, px in (("cascade", 1.0), ("level 0", level0_px), ("level 2", 0.5))}  # as JSON sorts them
        path = tmp_path / f"summary_{level0_px}.json"
        path.write_text(json.dumps({"preset": "tiny", "steps": 1, "alignment_offsets": stats}))
        return train_section.render([str(path)], ReportContext(config={}))

    bad, good = page(63.4), page(0.7)
    assert "level 0 63.4 px (50 % of taps open)" in bad and "verdict bad" in bad
    assert "<b>level 0 diverged</b>" in bad
    assert "level 0 0.7 px" in good and "diverged" not in good and "verdict bad" not in good
    assert good.index("level 2") < good.index("level 0") < good.index("cascade")  # coarse to fine


def test_the_weights_section_shows_the_snow_free_check_and_flags_a_model_that_changes_frames(tmp_path):
    import json

    from marinesnow.metrics.ood import SNOW_FREE_CHANGED_MAX
    from marinesnow.report import weights

    info = {"sha256": "ab" * 32, "steps": 10, "device": "cpu", "command": "make it",
            "out_of_domain": {"items": 1, "mean_psnr_gain_db": 1.0, "min_psnr_gain_db": 0.5, "mean_colour_shift": 0.1},
            "out_of_domain_items": []}
    meta = tmp_path / "tiny.json"
    meta.write_text(json.dumps(info))
    ctx = ReportContext(config={"train": {"init": "shipped"}})
    assert "predates the snow-free check" in weights.render([str(meta)], ctx)
    assert "10 pre-training steps" in weights.render([str(meta)], ctx)
    info["init"] = {"path": "stage1/model.pt", "steps": 3200}  # a second stage: both stages' steps
    meta.write_text(json.dumps(info))
    assert "3200 + 10 pre-training steps" in weights.render([str(meta)], ctx)
    for changed, bad in ((0.0, False), (SNOW_FREE_CHANGED_MAX * 30, True)):
        info["snow_free"] = {"items": 4, "mean_psnr_vs_input": 60.0, "min_psnr_vs_input": 45.5,
                             "max_colour_shift": 0.1, "mean_changed": changed / 2, "max_changed": changed}
        meta.write_text(json.dumps(info))
        html = weights.render([str(meta)], ctx)
        line = next(p for p in html.split("<p ") if "Snow-free frames" in p)
        assert ("bad" in line.split(">")[0]) == bad, line
        assert f"{changed:.3%} of a frame changed" in line and "45.5 dB" in line
    # with the real frames scored apart, the bar judges them; the renders' light snow is a note
    info["snow_free_real"] = {**info["snow_free"], "items": 2, "max_changed": 0.0, "mean_changed": 0.0}
    meta.write_text(json.dumps(info))
    html = weights.render([str(meta)], ctx)
    line = next(p for p in html.split("<p ") if "Real snow-free frames" in p)
    assert "bad" not in line.split(">")[0] and "(2 windows" in line
    assert f"With the rendered clean clips too (4 windows): {SNOW_FREE_CHANGED_MAX * 30:.3%} at worst" in html
    for gain, bad in ((2.1, False), (1.9, True)):  # the test's own set, judged by the same bars
        info["test_ood"] = {"strength_1.0": {"items": 10, "mean_psnr_gain_db": gain, "min_psnr_gain_db": 0.6,
                                             "mean_colour_shift": 0.1}}
        meta.write_text(json.dumps(info))
        line = next(p for p in weights.render([str(meta)], ctx).split("<p ") if "test's out-of-domain set" in p)
        assert ("bad" in line.split(">")[0]) == bad and f"{gain:+.2f} dB (worst +0.60)" in line


def test_the_enhancement_section_names_the_kept_overlay_boxes(tmp_path):
    import json

    from marinesnow.report import enhance

    def stats(method, seq, keep):
        d = tmp_path / method
        d.mkdir(exist_ok=True)
        p = d / f"{seq}.json"
        p.write_text(json.dumps({"method": method, "kind": method, "frames": 4, "fps_processed": 2.0,
                                 "settings": {"kind": method}, "keep": keep}))
        return str(p)

    plain = [stats("none", "s1", []), stats("none", "s2", [])]
    assert "Left exactly as recorded" not in enhance.render(plain, ReportContext(config={}))
    html = enhance.render(plain[:1] + [stats("none", "s2", [[0, 0, 40, 12], [5, 6, 7, 8]])], ReportContext(config={}))
    assert "Left exactly as recorded" in html and "s2: [0, 0, 40, 12], [5, 6, 7, 8]." in html and "s1:" not in html
