"""Plan-time checks (issue 15, items 2 and 4): `snakemake -n` stops with one line naming the key
for what can be known before anything runs, and adding footage is planned from files, whatever
Snakemake's metadata store holds. Real Snakemake on copies of the workflow."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest
import yaml
from conftest import make_h264, make_stand_in
from workflow_util import copy_workflow, job_stats, snakemake


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> tuple[Path, dict]:
    root = tmp_path_factory.mktemp("checks")
    rec = make_stand_in(root / "rec.mp4", 30, w=64, h=48, fps=10)
    config = {
        "recordings": {"rec": {"path": str(rec)}},
        "clean_clips": {"a": {"recording": "rec", "start": 0, "end": 4}},
        "snow_clips": {"s": {"recording": "rec", "start": 5, "end": 9, "patches": [[0, 0, 32, 24]]}},
        "eval_sequences": {"e": {"recording": "rec", "start": 10, "end": 14}},
    }
    return copy_workflow(root / "repo", config), config


def plan_error(work: Path, extra: dict) -> str:
    (work / "extra.yaml").write_text(yaml.safe_dump(extra))
    r = snakemake(work, "-n", "--configfile", "config/config.yaml", "extra.yaml", check=False)
    assert r.returncode == 2, (r.returncode, r.stdout[-2000:], r.stderr[-2000:])  # as the marinesnow commands
    lines = [ln for ln in r.stderr.splitlines() if ln.strip() and not ln.startswith("Using workflow")]
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr[-3000:]
    return lines[0]


def test_the_small_config_plans(small):
    work, _ = small
    r = snakemake(work, "-n")
    assert job_stats(r.stdout + r.stderr)["clips"] == 3


CASES = [
    ({"recordings": {"dive42": {"path": "/nonexistent/dive42.mp4"}},
      "eval_sequences": {"d": {"recording": "dive42", "start": 0, "end": 5}}},
     "key 'recordings.dive42.path': /nonexistent/dive42.mp4 does not exist"),
    ({"eval_sequences": {"late": {"recording": "rec", "start": 20, "end": 45}}},
     "key 'eval_sequences.late.end': 45 s is past the end of recording 'rec'"),
    ({"snow_clips": {"s": {"recording": "rec", "start": 5, "end": 9, "patches": [[40, 0, 32, 24]]}}},
     "key 'snow_clips.s.patches.0': box [40, 0, 32, 24] is outside the 64x48 frame"),
    ({"dataset": {"holdout": {"clean": ["nope"]}}}, "key 'dataset.holdout.clean.0': 'nope' is not one of"),
    ({"dataset": {"holdout": {"masks": ["zz/p0"]}}}, "key 'dataset.holdout.masks.0': 'zz/p0'"),
    ({"enhance": {"methods": {"median_spatial": {"k": 4}}}}, "enhance.methods.median_spatial.k: 4 is not valid"),
    ({"enhance": {"keep": [[0, 0, 64, 8], [60, 40, 8, 8]]}},
     "key 'enhance.keep.1': box [60, 40, 8, 8] is outside the 64x48 frame of 'rec'"),
    ({"eval_sequences": {"e": {"recording": "rec", "start": 10, "end": 14, "keep": [[0, 0, 5]]}}},
     "key 'eval_sequences.e.keep.0'"),
]


@pytest.mark.parametrize("extra,message", CASES, ids=["missing", "past-end", "box", "holdout", "holdout-mask", "even-k",
                                                      "keep-outside", "keep-short"])
def test_a_dry_run_stops_with_one_line(small, extra, message):
    work, _ = small
    assert message in plan_error(work, extra)


def test_paper_config_before_its_recordings_exist(tmp_path):
    work = copy_workflow(tmp_path / "repo")
    r = snakemake(work, "-n", "--configfile", "config/paper.yaml", check=False)
    assert r.returncode == 2, r.stderr[-2000:]
    assert re.search(r"key 'recordings\.\w+\.path': data/paper/\w+\.mp4 does not exist", r.stderr), r.stderr[-2000:]


def _fake_results(work: Path) -> None:
    """Every output the plan names, as a small file (a dry run only looks at names and times),
    dated by Snakemake's own --touch in the order of the DAG; the report page records the hash
    of the config, as the report rule writes it."""
    r = snakemake(work, "-n")
    for m in re.finditer(r"^    output: (.*)$", r.stdout, re.M):
        for f in m.group(1).split(", "):
            p = work / f.strip()
            if p.suffix == ".stills":
                p.mkdir(parents=True, exist_ok=True)
            else:
                p.parent.mkdir(parents=True, exist_ok=True)
                p.write_text("x")
    snakemake(work, "--touch", "-j1")
    digest = (work / "results" / "config.sha256").read_text().strip()
    with open(work / "results" / "report.html", "a") as f:
        f.write(f"\n<!-- marinesnow-config-sha256: {digest} -->\n")
    snakemake(work, "--touch", "-j1")


@pytest.mark.slow
def test_a_new_sequence_is_planned_without_snakemake_metadata(tmp_path):
    """Snakemake 9 plans a job whose outputs exist only for newer inputs or for changes that
    .snakemake/metadata records (the INPUT trigger: the report's set of inputs grew); without that
    store a new sequence was 'Nothing to be done'. The report's config-hash input makes it files."""
    root = tmp_path
    rec = make_h264(root / "rec.mp4", 150, gop_s=2.0)
    config = {"recordings": {"rec": {"path": str(rec)}},
              "eval_sequences": {"e": {"recording": "rec", "start": 0, "end": 4}},
              "clips": {"preview": False}, "enhance": {"methods": {"none": {}}, "preview": False, "stills": 0}}
    work = copy_workflow(root / "repo", config)
    _fake_results(work)
    shutil.rmtree(work / ".snakemake")
    assert "Nothing to be done" in snakemake(work, "-n").stdout  # the page records this config
    new = make_h264(root / "new.mp4", 60, gop_s=2.0)
    (work / "extra.yaml").write_text(yaml.safe_dump({
        "recordings": {"new": {"path": str(new)}}, "eval_sequences": {"e2": {"recording": "new", "start": 1, "end": 5}}}))
    for _ in range(2):  # with the store as the first dry run left it, and without it
        shutil.rmtree(work / ".snakemake", ignore_errors=True)
        r = snakemake(work, "-n", "--configfile", "config/config.yaml", "extra.yaml")
        assert job_stats(r.stdout + r.stderr) == {"clips": 1, "enhance": 1, "metrics": 1, "metrics_summary": 1,
                                                 "report": 1}
    # back to the config the results were made with: nothing to do (the dry runs changed nothing)
    shutil.rmtree(work / ".snakemake")
    assert "Nothing to be done" in snakemake(work, "-n").stdout


def test_a_duplicate_key_in_a_config_file_names_the_file_and_line(small):
    work, _ = small
    (work / "dup.yaml").write_text("seed: 1\nseed: 2\n")
    r = snakemake(work, "-n", "--configfile", "config/config.yaml", "dup.yaml", check=False)
    assert r.returncode == 2 and "dup.yaml:2: is not valid YAML (duplicate key 'seed')" in r.stderr, r.stderr[-2000:]


def test_a_yaml_syntax_error_in_the_default_config_names_the_file_and_line(small, tmp_path):
    """`make report` (plain `snakemake`) reads config/config.yaml through the Snakefile's
    `configfile:`, which the Snakefile reads first with our loader."""
    work, _ = small
    text = (work / "config" / "config.yaml").read_text()
    try:
        (work / "config" / "config.yaml").write_text("seed: 0\nrecordings: {rec: {path: x.mp4}\nclips: {}\n")
        r = snakemake(work, "-n", check=False)
    finally:
        (work / "config" / "config.yaml").write_text(text)
    lines = [ln for ln in r.stderr.splitlines() if ln.strip() and not ln.startswith("Using workflow")]
    assert r.returncode == 2 and len(lines) == 1, r.stderr[-2000:]
    assert lines[0].startswith("marinesnow: config error: config/config.yaml:3: is not valid YAML"), lines[0]


def test_a_yaml_syntax_error_in_a_configfile_is_snakemakes_own_message(small):
    """What Snakemake 9 does with a YAML syntax error in a --configfile, documented (README "What
    happens on bad input"): it reads the file in its command line parser, before the Snakefile
    runs, and replaces the YAML error by a fixed message naming neither the file nor the line
    (on stdout), exit status 1. No workflow code can improve that without patching Snakemake; this test fails
    when Snakemake's message changes, so that the README is updated."""
    work, _ = small
    (work / "bad.yaml").write_text("seed: 0\nrecordings: {rec: {path: x.mp4}\n")
    r = snakemake(work, "-n", "--configfile", "config/config.yaml", "bad.yaml", check=False)
    lines = [ln for ln in r.stdout.splitlines() if ln.strip()]  # on stdout: its logger is not set up yet
    assert r.returncode == 1, r.stderr[-2000:]
    assert lines == ["WorkflowError:", "Config file is not valid JSON or YAML. In case of YAML, make sure to not mix "
                                       "whitespace and tab indentation."], lines
    assert "bad.yaml" not in r.stdout + r.stderr
