"""The real Snakemake workflow on small generated recordings: clips, report, reruns, bad config."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import make_h264, pattern_frame
from workflow_util import copy_workflow, planned_jobs, snakemake, write_config

from marinesnow.clips import video


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("wf")
    rec = make_h264(root / "rec.mp4", 300, gop_s=5.0)  # 30 s, keyframe every 5 s
    frames = root / "frames"
    frames.mkdir()
    for i in range(20):
        cv2.imwrite(str(frames / f"f_{i:03d}.png"), pattern_frame(i, 40, 56)[:, :, ::-1])
    config = {
        "recordings": {"rec": {"path": str(rec)}, "pool": {"path": str(frames), "fps": 2}},
        "clean_clips": {"a": {"recording": "rec", "start": "00:00:07.300", "end": "00:00:12.000"},
                        "b": {"recording": "pool", "start": 1, "end": 6}},
        "eval_sequences": {"e": {"recording": "rec", "start": 20, "end": 24.5}},
        "clips": {"preview": True},
        "enhance": {"methods": {"none": {}, "median_temporal": {"k": 3, "frames": 3},
                                "copy": {"kind": "external", "command": "cp {input} {output}"}},
                    "stills": 2, "keep": [[0, 0, 20, 6]]},  # a burnt-in overlay every method leaves alone
    }
    return copy_workflow(root / "repo", config)


@pytest.mark.slow  # a whole-workflow run: make test-all
def test_report_from_real_outputs_and_idempotent(workdir):
    snakemake(workdir, "-j2", "results/report.html")
    report = (workdir / "results" / "report.html").read_text()
    assert report.count("<tr>") >= 3 + 2  # clip rows plus provenance rows
    assert report.count('src="data:image/png;base64,') >= 3 * 4
    for kind, cid, n in [("clean", "a", 47), ("clean", "b", 10), ("eval", "e", 45)]:
        meta = json.loads((workdir / f"results/clips/{kind}/{cid}.json").read_text())
        assert meta["frame_count"] == n and f">{cid}<" in report
        assert video.probe(workdir / f"results/clips/{kind}/{cid}.preview.mp4").frame_count == n
    eval_clip = video.read_video(workdir / "results/clips/eval/e.mkv")
    for method in ("none", "median_temporal", "copy"):
        out = workdir / f"results/enhanced/{method}/e.mkv"
        got = video.read_video(out)
        assert got.shape == eval_clip.shape and video.probe(out).fps == 10
        assert len(list((workdir / f"results/enhanced/{method}/e.stills").glob("*.png"))) == 2
        assert f">{method}<" in report
    assert np.array_equal(video.read_video(workdir / "results/enhanced/copy/e.mkv"), eval_clip)
    median = video.read_video(workdir / "results/enhanced/median_temporal/e.mkv")
    assert np.array_equal(median[:, :6, :20], eval_clip[:, :6, :20]) and not np.array_equal(median, eval_clip)
    assert json.loads((workdir / "results/enhanced/median_temporal/e.json").read_text())["keep"] == [[0, 0, 20, 6]]
    r = snakemake(workdir, "-j2", "results/report.html")
    assert "Nothing to be done" in r.stdout + r.stderr


@pytest.mark.slow  # a whole-workflow run: make test-all
def test_changing_a_clip_reruns_only_it_and_the_report(workdir):
    import yaml

    cfg_path = workdir / "config" / "config.yaml"
    original = cfg_path.read_text()
    cfg = yaml.safe_load(original)
    cfg["clean_clips"]["a"]["end"] = "00:00:11.000"
    try:
        write_config(workdir, cfg)
        assert planned_jobs(workdir) == {"clips": 1, "report": 1}
    finally:
        cfg_path.write_text(original)
    assert planned_jobs(workdir) == {}


@pytest.mark.parametrize("edit,words", [
    (lambda c: c["clean_clips"]["a"].update(start=13), "key 'clean_clips.a': start 13 is not before end"),
    (lambda c: c["clean_clips"]["a"].update(recording="nope"), "key 'clean_clips.a.recording': unknown recording 'nope'"),
    (lambda c: c["recordings"].update(x={"path": "somewhere/frames"}), "key 'recordings.x': a folder of frames needs 'fps'"),
    (lambda c: c.update(clipz={}), "unknown key(s) 'clipz'"),
    (lambda c: c["eval_sequences"]["e"].update(end="1:2:3:4"), "key 'eval_sequences.e.end'"),
])
def test_invalid_config_stops_with_one_line(tmp_path, workdir, edit, words):
    import yaml

    bad = copy_workflow(tmp_path / "bad", yaml.safe_load((workdir / "config" / "config.yaml").read_text()))
    cfg = yaml.safe_load((bad / "config" / "config.yaml").read_text())
    edit(cfg)
    write_config(bad, cfg)
    r = snakemake(bad, "-j1", "results/report.html", check=False)
    assert r.returncode != 0
    lines = [l for l in (r.stdout + r.stderr).splitlines() if "config error" in l]
    assert len(lines) == 1 and words in lines[0], r.stdout + r.stderr
    assert not (bad / "results").exists()


def test_range_beyond_recording_fails_the_rule_and_leaves_nothing(tmp_path, workdir):
    import yaml

    bad = copy_workflow(tmp_path / "beyond", yaml.safe_load((workdir / "config" / "config.yaml").read_text()))
    cfg = yaml.safe_load((bad / "config" / "config.yaml").read_text())
    cfg["eval_sequences"]["e"]["end"] = 45
    write_config(bad, cfg)
    r = snakemake(bad, "-j1", "results/clips/eval/e.mkv", check=False)
    assert r.returncode != 0
    # caught when the workflow starts (the recording is probed), before any job runs
    assert "key 'eval_sequences.e.end': 45 s is past the end of recording 'rec'" in r.stdout + r.stderr
    assert not list((bad / "results" / "clips").rglob("e.*")) if (bad / "results" / "clips").exists() else True
