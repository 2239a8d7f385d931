"""What the workflow plans (real `snakemake -n` on copies of the repository's workflow): with
each profile, at paper scale, and after a user adds footage to the config."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml
from workflow_util import REPO, copy_workflow, job_stats, planned_jobs, snakemake


def expected_demo_jobs(cfg: dict) -> dict[str, int]:
    """The jobs of a full run, counted from the config (not from the workflow)."""
    sims = [r for r in cfg["simulate"]["recordings"].values() if not r.get("optional")]
    clips = len(cfg["clean_clips"]) + len(cfg["snow_clips"]) + len(cfg["eval_sequences"])
    runs = len(cfg["enhance"]["methods"]) * len(cfg["eval_sequences"])
    return {"simulate": len(sims), "clips": clips, "masks": len(cfg["snow_clips"]),
            "frame_store": len(cfg["clean_clips"]), "manifest": 1, "train": 1,
            # every rendered evaluation sequence has a clean twin, measured like a method, as rendered
            # and as delivered (the two ceilings)
            "enhance": runs, "metrics": runs + 2 * len(cfg["eval_sequences"]), "metrics_summary": 1, "report": 1}


def job_blocks(out: str) -> dict[str, list[str]]:
    """Rule name -> the text of each planned job in a dry run's output."""
    blocks: dict[str, list[str]] = {}
    for m in re.finditer(r"^(?:localrule|rule) (\w+):\n((?:    .*\n?)*)", out, re.M):
        blocks.setdefault(m.group(1), []).append(m.group(2))
    return blocks


@pytest.fixture(scope="module")
def demo_copy(tmp_path_factory) -> Path:
    return copy_workflow(tmp_path_factory.mktemp("plans") / "repo")


def test_default_profile_plans_the_whole_demo(demo_copy):
    cfg = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    assert planned_jobs(demo_copy) == expected_demo_jobs(cfg)  # profiles/default is picked up by itself
    r = snakemake(demo_copy, "-n", "--profile", "profiles/default", "results/report.html")
    assert "total" in r.stdout


def test_slurm_profile_plans_the_same_jobs_with_cluster_resources(demo_copy):
    cfg = yaml.safe_load((REPO / "config" / "config.yaml").read_text())
    r = snakemake(demo_copy, "-n", "--profile", "profiles/slurm", "results/report.html")
    out = r.stdout + r.stderr
    blocks = job_blocks(out)
    assert job_stats(out) == expected_demo_jobs(cfg)
    assert all("mem_mb=64000" in b and "cpus_per_task=16" in b for b in blocks["train"])
    assert all("mem_mb=32000" in b for b in blocks["enhance"] + blocks["metrics"])
    # the demo trains and enhances on the CPU: no GPU is asked for
    assert not any(re.search(r"\bgpu=[1-9]", b) for b in blocks["train"] + blocks["enhance"])


@pytest.fixture(scope="module")
def paper_copy(tmp_path_factory) -> Path:
    """config/paper.yaml with a stand-in at every recording path: a 2048x1080 header of an hour (a
    dry run probes each recording's duration and size, decoding nothing)."""
    from conftest import make_stand_in

    work = copy_workflow(tmp_path_factory.mktemp("paper") / "repo")
    cfg = yaml.safe_load((work / "config" / "paper.yaml").read_text())
    for rec in cfg["recordings"].values():
        make_stand_in(work / rec["path"], 3600)
    return work


def test_paper_config_plans_300_plus_10_sequences_on_gpus(paper_copy):
    cfg = yaml.safe_load((paper_copy / "config" / "paper.yaml").read_text())
    r = snakemake(paper_copy, "results/report.html", "-n", "--profile", "profiles/slurm",
                  "--configfile", "config/paper.yaml")
    out = r.stdout + r.stderr
    blocks = job_blocks(out)
    counts = job_stats(out)
    methods, seqs = len(cfg["enhance"]["methods"]), len(cfg["eval_sequences"])
    assert counts == {"clips": len(cfg["clean_clips"]) + len(cfg["snow_clips"]) + seqs,
                      "masks": len(cfg["snow_clips"]), "frame_store": len(cfg["clean_clips"]),
                      "manifest": 1, "train": 1, "enhance": methods * seqs, "metrics": methods * seqs,
                      "metrics_summary": 1, "report": 1}
    assert "simulate" not in counts  # real footage: nothing is rendered
    # the manifest job says what it will compose: the paper's 300 training + 10 test sequences
    assert "300 train + 10 test sequences of 280 frames" in out
    # GPUs where the config asks for CUDA: training (train.gpus) and the model method only
    (train,) = blocks["train"]
    assert re.search(r"\bgpu=1\b", train) and "mem_mb=64000" in train
    gpu_jobs = [b for b in blocks["enhance"] if re.search(r"\bgpu=1\b", b)]
    assert len(gpu_jobs) == seqs and all("enhanced/bvimamba/" in b for b in gpu_jobs)
    # DDP: more GPUs in the config, more GPUs asked for (a second config file merges into the first)
    (paper_copy / "config" / "gpus4.yaml").write_text("train: {gpus: 4}\n")
    r2 = snakemake(paper_copy, "results/train/model.pt", "-n", "--profile", "profiles/slurm",
                   "--configfile", "config/paper.yaml", "config/gpus4.yaml")
    (train4,) = job_blocks(r2.stdout + r2.stderr)["train"]
    assert re.search(r"\bgpu=4\b", train4) and "mem_mb=64000" in train4


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> Path:
    """A small workflow run to the end: one recording, a clean clip and an evaluation sequence."""
    from conftest import make_h264

    root = tmp_path_factory.mktemp("footage")
    rec = make_h264(root / "rec.mp4", 120, gop_s=2.0)
    config = {
        "recordings": {"rec": {"path": str(rec)}},
        "clean_clips": {"a": {"recording": "rec", "start": 0, "end": 4}},
        "eval_sequences": {"e": {"recording": "rec", "start": 6, "end": 9}},
        "clips": {"preview": False},
        "enhance": {"methods": {"none": {}, "median_spatial": {"k": 3}}, "preview": False, "stills": 1},
        "metrics": {"sfm": {"stride": 2}, "dense": {"backend": "cpu"}},
    }
    work = copy_workflow(root / "repo", config)
    snakemake(work, "-j2", "results/report.html")
    return work


@pytest.mark.slow  # a whole-workflow run: make test-all
def test_adding_footage_plans_only_the_new_clips_and_what_depends_on_them(built):
    from conftest import make_h264

    assert planned_jobs(built) == {}
    cfg_path = built / "config" / "config.yaml"
    original = cfg_path.read_text()
    cfg = yaml.safe_load(original)
    new = make_h264(built.parent / "new.mp4", 80, gop_s=2.0)
    cfg["recordings"]["dive2"] = {"path": str(new)}
    cfg["clean_clips"]["b"] = {"recording": "dive2", "start": 0, "end": 3}
    cfg["eval_sequences"]["e2"] = {"recording": "dive2", "start": 3, "end": 7}
    try:
        cfg_path.write_text(yaml.safe_dump(cfg, sort_keys=False))
        r = snakemake(built, "-n", "results/report.html")
        blocks = job_blocks(r.stdout + r.stderr)
        assert job_stats(r.stdout + r.stderr) == {
            "clips": 2, "enhance": 2, "metrics": 2, "metrics_summary": 1, "report": 1}
        outputs = " ".join(re.search(r"output: (.*)", b).group(1) for b in blocks["clips"])
        assert "results/clips/clean/b.mkv" in outputs and "results/clips/eval/e2.mkv" in outputs
        assert all("/e2" in b for b in blocks["enhance"] + blocks["metrics"])  # nothing for e again
    finally:
        cfg_path.write_text(original)
    assert planned_jobs(built) == {}
