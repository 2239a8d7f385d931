"""The default profile's core budget holds: two 2-thread jobs never run side by side on 2 cores.

Real Snakemake, the repository's own profiles/default, a two-rule workflow whose jobs record when
they ran. For local execution Snakemake stops counting threads when it is given both a core and
a job count (a profile's ``cores`` beside the ``-j2`` of ``make report``): the demo's 2-thread
train and metrics jobs then shared 2 cores, 4 threads."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from workflow_util import REPO, snakemake

SNAKEFILE = """
rule all:
    input: expand("out/{i}.txt", i=range(3))

rule job:
    output: "out/{i}.txt"
    threads: 2
    shell: "s=$(date +%s.%N); sleep 1; echo $s $(date +%s.%N) {threads} > {output}"
"""


def intervals(work: Path) -> list[tuple[float, float, int]]:
    rows = []
    for f in sorted((work / "out").glob("*.txt")):
        s, e, t = f.read_text().split()
        rows.append((float(s), float(e), int(t)))
    return sorted(rows)


@pytest.fixture
def work(tmp_path):
    shutil.copytree(REPO / "profiles", tmp_path / "profiles")
    (tmp_path / "Snakefile").write_text(SNAKEFILE)
    return tmp_path


@pytest.mark.parametrize("args", [["-j2"], []], ids=["-j2 (make report)", "no budget (the profile's)"])
def test_jobs_never_share_the_cores(work, args):
    snakemake(work, *args, timeout=300)
    runs = intervals(work)
    assert len(runs) == 3
    assert all(t == 2 for _, _, t in runs)
    for (_, end, _), (start, _, _) in zip(runs, runs[1:]):
        assert start >= end, f"two 2-thread jobs ran side by side on 2 cores: {runs}"


def test_the_profile_gives_the_budget_as_jobs():
    # `cores` here beside a command-line -jN is what let jobs share cores
    text = (REPO / "profiles" / "default" / "config.yaml").read_text()
    keys = {line.split(":")[0] for line in text.splitlines() if line and not line.startswith((" ", "#"))}
    assert "jobs" in keys and "cores" not in keys
