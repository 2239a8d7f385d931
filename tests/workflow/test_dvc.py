"""dvc.yaml with real DVC and Snakemake, on a tiny rendered demo in a temporary git repository.

One stage per phase, each running Snakemake for that phase only: `dvc repro` runs them all, a
second runs none, a training setting reruns training and what follows it; `dvc push` to a
folder remote and `dvc pull` in a fresh clone restore everything, so that nothing runs again
there (no .snakemake/ metadata, checkout mtimes in any order), and an enhancement setting
reruns enhancement, metrics and the report only; the same push and pull through the S3 API
(the repository's `s3` remote pointed at moto's S3 server on 127.0.0.1, as the README says for a
bucket of your own) (slow: about 3 minutes on 2 cores). A fast
check that the stages' rules cover the whole pipeline runs without the slow mark.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from workflow_util import REPO, TINY, copy_workflow, planned_jobs, snakemake, write_config

BIN = Path(sys.executable).parent
PHASES = ["simulate", "clips", "masks", "dataset", "train", "enhance", "metrics", "report"]
# What a DVC checkout needs beside the workflow files that copy_workflow copies.
DVC_FILES = ["dvc.yaml", ".dvcignore", ".gitignore", ".dvc/config", ".dvc/.gitignore", ".dvc/plots", "src/marinesnow"]

ENV = {**os.environ, "AWS_EC2_METADATA_DISABLED": "true", "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}",
       "GIT_AUTHOR_NAME": "test", "GIT_AUTHOR_EMAIL": "test@example.org",
       "GIT_COMMITTER_NAME": "test", "GIT_COMMITTER_EMAIL": "test@example.org"}


def stages() -> dict[str, dict]:
    return yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]


def allowed_rules(cmd: str) -> list[str]:
    return cmd.split("--allowed-rules", 1)[1].split()


def test_the_phases_cover_the_pipeline_and_their_code_exists(tmp_path):
    """Fast: every stage runs its own phase target, and together the stages' rules plan exactly
    the jobs of `snakemake results/report.html` (a rule missing from dvc.yaml fails here)."""
    assert list(stages()) == PHASES
    outs = {next(iter(o)) if isinstance(o, dict) else o for s in stages().values()
            for key in ("outs", "metrics", "plots") for o in s.get(key, [])}
    rules = []
    for name, stage in stages().items():
        assert stage["cmd"].startswith(f"snakemake phase_{name} --allowed-rules ")
        assert f"phase_{name}" in allowed_rules(stage["cmd"])
        rules += allowed_rules(stage["cmd"])
        for dep in stage["deps"]:
            assert (REPO / dep).exists() or any(dep == o or dep.startswith(o + "/") or o.startswith(dep + "/")
                                                 for o in outs), f"{name}: dep {dep} is neither code nor an out"
    work = copy_workflow(tmp_path / "repo")  # the embedded default
    whole = planned_jobs(work)
    r = snakemake(work, "-n", *(f"phase_{p}" for p in PHASES), "--allowed-rules", *rules)
    lines = (r.stdout + r.stderr).splitlines()
    by_phase = {}
    for line in lines[lines.index("Job stats:") + 3:]:
        parts = line.split()
        if len(parts) != 2 or parts[0] == "total":
            break
        by_phase[parts[0]] = int(parts[1])
    assert {k: v for k, v in by_phase.items() if not k.startswith("phase_") and k != "dvc_views"} == whole


def run(cwd: Path, *args: str, timeout: int = 900) -> str:
    r = subprocess.run(list(args), cwd=cwd, env=ENV, capture_output=True, text=True, timeout=timeout)
    out = r.stdout + r.stderr
    if r.returncode != 0:
        raise AssertionError(f"{' '.join(args)} failed ({r.returncode}):\n{out[-8000:]}")
    return out


def dvc(cwd: Path, *args: str) -> str:
    return run(cwd, str(BIN / "dvc"), *args)


def repro(cwd: Path) -> list[str]:
    """`dvc repro`; the stages it ran, in order."""
    return re.findall(r"^Running stage '([^']+)'", dvc(cwd, "repro"), re.M)


def commit(cwd: Path, message: str) -> None:
    run(cwd, "git", "add", "-A")
    run(cwd, "git", "commit", "-q", "-m", message)


def edit_config(cwd: Path, edit) -> None:
    cfg = yaml.safe_load((cwd / "config" / "config.yaml").read_text())
    edit(cfg)
    write_config(cwd, cfg)


@pytest.fixture(scope="module")
def project(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("dvc")
    work = copy_workflow(root / "repo", TINY)
    for name in DVC_FILES:
        src, dest = REPO / name, work / name
        dest.parent.mkdir(parents=True, exist_ok=True)
        if src.is_dir():
            shutil.copytree(src, dest, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(src, dest)
    run(work, "git", "init", "-q")
    commit(work, "workflow")
    return work


@pytest.mark.slow
def test_repro_runs_every_phase_then_nothing(project):
    assert repro(project) == PHASES
    for out in ["resources/demo/evalrec/video.mkv", "results/clips/eval/ev.mkv", "results/masks/ha/masks.npy",
                "results/dataset/manifest.parquet", "results/train/model.pt",
                "results/enhanced/bvimamba/ev.mkv", "results/metrics/summary.json", "results/report.html"]:
        assert (project / out).exists(), out
    commit(project, "dvc repro")
    assert repro(project) == []
    assert "up to date" in dvc(project, "status")


@pytest.mark.slow
def test_metrics_and_plots_are_declared(project):
    metrics = json.loads(dvc(project, "metrics", "show", "--json"))[""]["data"]
    figures = metrics["results/dvc/metrics.json"]["data"]
    # every method, and the clean twin (as rendered and as delivered) measured like one (the ceilings)
    assert set(figures) == {"ev/none", "ev/median_spatial", "ev/bvimamba", "ev/clean", "ev/clean_delivered"}
    assert figures["ev/none"]["keypoints_per_frame"] > 0 and 15 < figures["ev/none"]["psnr"] < 60  # vs the clean twin
    assert metrics["results/train/summary.json"]["data"]["steps"] == 2
    plots = json.loads(dvc(project, "plots", "show", "--json"))["data"]
    assert {"results/train/log.csv", "results/dvc/plots/keypoints/ev.csv",
            "results/dvc/plots/matches/ev.csv"} <= set(plots)
    keypoints = plots["results/dvc/plots/keypoints/ev.csv"][0]["content"]
    assert {row["method"] for row in keypoints["data"]["values"]} == {"none", "median_spatial", "bvimamba", "clean",
                                                                      "clean_delivered"}
    assert len(keypoints["data"]["values"]) == 5 * 16  # 16 frames per method
    assert len(plots["results/train/log.csv"][0]["content"]["data"]["values"]) == 2  # two steps


@pytest.mark.slow
def test_editing_video_io_makes_simulate_and_everything_after_stale(project):
    """The stages depend on the subpackages they import (dvc.yaml deps by folder): an edit of
    clips/video.py, which the renderer writes its recordings with, stales every stage."""
    video = project / "src/marinesnow/clips/video.py"
    original = video.read_text()
    video.write_text(original + "\n# an edit\n")
    try:
        stale = json.loads(dvc(project, "status", "--json"))
        assert set(stale) == set(PHASES), stale
        assert any("src/marinesnow/clips" in json.dumps(c) for c in stale["simulate"])
    finally:
        video.write_text(original)
    assert "up to date" in dvc(project, "status")


@pytest.mark.slow
def test_a_training_setting_reruns_training_and_what_follows(project):
    edit_config(project, lambda c: c["train"].update(batch_size=2))
    assert repro(project) == ["train", "enhance", "metrics", "report"]
    commit(project, "train with batch 2")
    assert repro(project) == []


@pytest.mark.slow
def test_push_then_pull_in_a_fresh_clone_runs_nothing_upstream(project, tmp_path):
    dvc(project, "remote", "add", "-d", "folder", str(tmp_path / "remote"))
    commit(project, "a folder remote")
    dvc(project, "push")
    clone = tmp_path / "clone"
    run(tmp_path, "git", "clone", "-q", str(project), str(clone))
    dvc(clone, "pull")
    assert_pulled_whole(project, clone)
    edit_config(clone, lambda c: c["enhance"]["methods"]["median_spatial"].update(k=5))
    assert repro(clone) == ["enhance", "metrics", "report"]
    assert not (clone / "results/logs/train").exists()  # Snakemake never ran an earlier rule here


def assert_pulled_whole(project: Path, clone: Path) -> None:
    """Every tracked output came back in ``clone``, and nothing reruns there."""
    assert (clone / "results/train/model.pt").read_bytes() == (project / "results/train/model.pt").read_bytes()
    assert (clone / "results/report.html").read_bytes() == (project / "results/report.html").read_bytes()
    assert not (clone / ".snakemake").exists()
    assert repro(clone) == []


@pytest.fixture
def s3_endpoint():
    """moto's S3 server on 127.0.0.1 (a free port) with an empty bucket ``marinesnow-test``."""
    import logging

    import boto3
    from moto.server import ThreadedMotoServer

    logging.getLogger("werkzeug").setLevel(logging.WARNING)  # not a line per request

    server = ThreadedMotoServer(ip_address="127.0.0.1", port=0, verbose=False)
    server.start()
    host, port = server.get_host_and_port()
    url = f"http://{host}:{port}"
    boto3.client("s3", endpoint_url=url, region_name="us-east-1", **S3_KEYS).create_bucket(Bucket="marinesnow-test")
    yield url
    server.stop()


S3_KEYS = {"aws_access_key_id": "testing", "aws_secret_access_key": "testing"}


def use_s3(cwd: Path, endpoint: str) -> None:
    """The repository's example remote `s3` on the test server: the url (committed), then the
    endpoint and keys with --local (.dvc/config.local, kept out of git: each clone sets its own)."""
    dvc(cwd, "remote", "modify", "s3", "url", "s3://marinesnow-test/cache")
    dvc(cwd, "remote", "modify", "--local", "s3", "endpointurl", endpoint)
    for key, value in S3_KEYS.items():
        dvc(cwd, "remote", "modify", "--local", "s3", key.removeprefix("aws_"), value)


@pytest.mark.slow
def test_push_then_pull_through_an_s3_api(project, tmp_path, s3_endpoint):
    use_s3(project, s3_endpoint)
    commit(project, "the s3 remote on a bucket")
    assert "config.local" in run(project, "git", "check-ignore", "-v", ".dvc/config.local")
    dvc(project, "push", "-r", "s3")
    clone = tmp_path / "clone"
    run(tmp_path, "git", "clone", "-q", str(project), str(clone))
    use_s3(clone, s3_endpoint)
    dvc(clone, "pull", "-r", "s3")
    assert_pulled_whole(project, clone)
