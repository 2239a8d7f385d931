"""The tiny workflow on a real SLURM cluster: tools/slurm-local.sh starts a single-node cluster
with accounting (munged, MariaDB, slurmdbd, slurmctld, slurmd; 2 CPUs, partition `main`) and
`snakemake --profile profiles/slurm --profile profiles/slurm-local` runs every job through
sbatch. Every planned job is a COMPLETED SLURM job (sacct), the outputs equal a local run's,
a second run submits nothing, and train.gpus: 2 on the CPU runs two torchrun ranks in one
allocation with the weights of the local two-process run. Needs root (the script installs and
starts system daemons): skipped elsewhere, except in CI (CI=true), where it must run.
About 11-13 minutes on 2 cores (20 SLURM jobs of 15-50 s each, most of it Snakemake starting in
every job, beside a local run of the same workflow).
"""

from __future__ import annotations

import copy
import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from conftest import NO_SLURM_CONF
from workflow_util import REPO, SNAKEMAKE, TINY, copy_workflow, planned_jobs, snakemake, write_config

from marinesnow.models.checkpoint import load_model, model_meta

pytestmark = pytest.mark.slow

SCRIPT = REPO / "tools" / "slurm-local.sh"
PROFILE = ("--profile", "profiles/slurm", "--profile", "profiles/slurm-local")
SUBMITTED = re.compile(r"has been submitted with SLURM jobid (\d+)")
DDP = {"gpus": 2, "device": "cpu"}


def unavailable() -> str | None:
    if os.geteuid() != 0:
        return "not root: tools/slurm-local.sh installs and starts system daemons (run as root, or CI=true)"
    if not shutil.which("sbatch") and not shutil.which("apt-get"):
        return "no SLURM installed and no apt-get to install it"
    return None


def slurm_local(*args: str, timeout: int) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(SCRIPT), *args], capture_output=True, text=True, timeout=timeout)


@pytest.fixture(scope="module")
def machine_slurm_conf():
    """The machine's own SLURM configuration for this module: the suite's conftest points
    SLURM_CONF at an empty file, which sbatch, sacct and the jobs' own Snakemake cannot use."""
    with pytest.MonkeyPatch.context() as mp:
        if os.environ.get("SLURM_CONF") == NO_SLURM_CONF:
            mp.delenv("SLURM_CONF")
        yield


@pytest.fixture(scope="module")
def cluster(machine_slurm_conf):
    """The single-node cluster, up for this module; stopped afterwards unless it already ran."""
    why = unavailable()
    if why:
        if os.environ.get("CI"):
            pytest.fail(f"CI must run the SLURM test, but {why}")
        pytest.skip(why)
    was_up = slurm_local("status", timeout=120).returncode == 0
    r = slurm_local("up", timeout=1200)
    if r.returncode != 0:
        pytest.fail((r.stderr.strip().splitlines() or [f"tools/slurm-local.sh up exited {r.returncode}"])[-1])
    yield
    if not was_up:
        slurm_local("down", timeout=300)


def sacct(ids: list[str]) -> list[dict[str, str]]:
    """One row per SLURM job (no steps): its id, rule comment, state, account, partition, CPUs."""
    fields = ["JobID", "JobName", "Comment", "State", "Account", "Partition", "AllocCPUS", "ReqMem", "Elapsed"]
    out = subprocess.run(["sacct", "-n", "-X", "-P", "-j", ",".join(ids), "-o", ",".join(fields)],
                         capture_output=True, text=True, timeout=60, check=True).stdout
    return [dict(zip(fields, line.split("|"))) for line in out.splitlines() if line]


def rule_of(comment: str) -> str:
    """The rule of the plugin's job comment ``rule_NAME`` or ``rule_NAME_wildcards_...``."""
    return re.fullmatch(r"rule_(.+?)(?:_wildcards_.*)?", comment).group(1)


def sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def weights(work: Path) -> dict[str, torch.Tensor]:
    return load_model(work / "results/train/model.pt").state_dict()


def equal(a: dict, b: dict) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def metrics(work: Path) -> list[dict]:
    """The rows of results/metrics/summary.json without their timings (which no two runs share)."""
    rows = json.loads((work / "results/metrics/summary.json").read_text())["rows"]
    return [{k: v for k, v in row.items() if not k.startswith("time_")} for row in rows]


@pytest.fixture(scope="module")
def runs(cluster, tmp_path_factory):
    """The tiny workflow through SLURM and, beside it, locally; the SLURM run's planned jobs and output."""
    root = tmp_path_factory.mktemp("slurm")
    on_slurm, local = copy_workflow(root / "slurm", TINY), copy_workflow(root / "local", TINY)
    planned = planned_jobs(on_slurm)
    out = snakemake(on_slurm, *PROFILE, "results/report.html", timeout=2400)
    run_output = out.stdout + out.stderr
    # The local run renders its own recordings first. Their lossless files must equal the SLURM
    # run's byte for byte. Their H.264 deliveries cannot: x264's macroblock-tree lookahead does
    # not repeat run to run on frames this small (160x96: 10 encodes of the same 16 frames in one
    # process gave up to 7 different streams; mbtree=0 gave one; the demo's 640x360 gave one in
    # 20). So the local run takes the SLURM run's deliveries and everything after is compared.
    sim = [f"{TINY['simulate']['out_dir']}/{name}/{f}" for name in TINY["simulate"]["recordings"]
           for f in ("video.mkv", "clean.mkv", "poses.txt", "intrinsics.json", "snow.npz", "depth.npz",
                     "video.mp4", "clean.mp4")]
    snakemake(local, "-j2", *sim)
    for path in sim:
        if path.endswith(".mp4"):
            shutil.copyfile(on_slurm / path, local / path)
        else:
            assert sha256(on_slurm / path) == sha256(local / path), path
    snakemake(local, "-j2", "results/report.html")
    return on_slurm, local, planned, run_output


SLURM_CLIENTS = {"sbatch", "srun", "salloc", "sacct", "sacctmgr", "squeue", "sinfo", "scontrol", "scancel", "sshare"}


def path_without_slurm(tmp: Path) -> str:
    """A PATH with the venv and every program of /usr/bin but SLURM's clients."""
    bin_dir = tmp / "bin"
    bin_dir.mkdir()
    for prog in Path("/usr/bin").iterdir():
        if prog.name not in SLURM_CLIENTS:
            (bin_dir / prog.name).symlink_to(prog)
    return f"{Path(sys.executable).parent}{os.pathsep}{bin_dir}"


def test_a_broken_cluster_is_one_line_not_a_hang(cluster, tmp_path):
    """No SLURM on PATH, a partition the cluster lacks, more CPUs than it has: a line that says
    so, within seconds."""
    env = {**os.environ, "PATH": path_without_slurm(tmp_path)}
    r = subprocess.run(["bash", str(SCRIPT), "status"], env=env, capture_output=True, text=True, timeout=60)
    assert r.returncode == 1 and "sbatch: not on PATH" in r.stdout
    work = copy_workflow(tmp_path / "repo", TINY)
    r = subprocess.run([str(SNAKEMAKE), "results/report.html", *PROFILE], cwd=work, env=env, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode != 0 and "No such file or directory: 'sacctmgr'" in r.stdout + r.stderr
    r = snakemake(work, "results/report.html", *PROFILE, "--default-resources", "slurm_partition=nope",
                  check=False, timeout=120)
    assert r.returncode != 0 and "invalid partition specified: nope" in r.stdout + r.stderr
    # more CPUs than the node has: refused at sbatch (EnforcePartLimits), not pending for ever
    r = snakemake(work, "results/report.html", *PROFILE, "--default-resources", "cpus_per_task=16",
                  check=False, timeout=120)
    assert r.returncode != 0 and "More processors requested than permitted" in r.stdout + r.stderr


def test_every_job_ran_as_a_slurm_job(runs):
    on_slurm, _, planned, output = runs
    ids = SUBMITTED.findall(output)
    # 20 + the clean twin measured like a method, lossless and as delivered
    assert len(ids) == sum(planned.values()) == 22, output[-3000:]
    jobs = sacct(ids)
    assert sorted(j["JobID"] for j in jobs) == sorted(ids)
    assert {(j["State"], j["Account"], j["Partition"]) for j in jobs} == {("COMPLETED", "marinesnow", "main")}
    assert len({j["JobName"] for j in jobs}) == 1  # the plugin names every job of one run by its run id
    by_rule: dict[str, int] = {}
    for j in jobs:
        by_rule[rule_of(j["Comment"])] = by_rule.get(rule_of(j["Comment"]), 0) + 1
    assert by_rule == planned
    assert (on_slurm / "results/report.html").stat().st_size > 10_000


def test_the_outputs_equal_a_local_run(runs):
    on_slurm, local, _, _ = runs
    for out in ["results/dataset/manifest.parquet", "results/dataset/summary.json", "results/clips/eval/ev.mkv",
                "results/enhanced/median_spatial/ev.mkv", "results/enhanced/bvimamba/ev.mkv"]:
        assert sha256(on_slurm / out) == sha256(local / out), out
    assert equal(weights(on_slurm), weights(local))  # model.pt's bytes differ: it records when and where
    assert metrics(on_slurm) == metrics(local)


def test_a_second_run_submits_nothing(runs):
    on_slurm = runs[0]
    r = snakemake(on_slurm, *PROFILE, "results/report.html", timeout=600)
    assert "Nothing to be done" in r.stdout + r.stderr
    assert not SUBMITTED.search(r.stdout + r.stderr)


def test_ddp_as_one_slurm_job_matches_the_local_two_process_run(runs):
    """train.gpus: 2 on the CPU (gloo): two torchrun ranks inside one 2-CPU allocation."""
    on_slurm, local, _, _ = runs
    one_process = weights(on_slurm)
    config = copy.deepcopy(TINY)
    config["train"].update(DDP)
    for work in (on_slurm, local):
        write_config(work, config)
    r = snakemake(on_slurm, *PROFILE, "results/train/model.pt", timeout=1200)
    ids = SUBMITTED.findall(r.stdout + r.stderr)
    assert len(ids) == 1, r.stdout[-3000:]
    (job,) = sacct(ids)
    assert (rule_of(job["Comment"]), job["State"], job["AllocCPUS"]) == ("train", "COMPLETED", "2")
    snakemake(local, "-j2", "results/train/model.pt")  # the same two ranks under torchrun, locally
    a, b = (w / "results/train/model.pt" for w in (on_slurm, local))
    assert model_meta(a)["processes"] == model_meta(b)["processes"] == 2
    wa, wb = weights(on_slurm), weights(local)
    worst = max(float((wa[k] - wb[k]).abs().max()) for k in wb)
    assert worst <= 1e-5, worst  # the tolerance of tests/train/test_train.py's DDP test
    assert not equal(wa, one_process)  # two ranks of batch 1 are one global batch of 2: other weights
