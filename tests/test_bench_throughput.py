"""bench/bench_throughput.py's child processes run on this checkout: the benchmark is how issue 16's
figures are measured, and a model whose window is not the paper's 5 frames (the demo's 3-frame
tiny) once broke its training job."""

from __future__ import annotations

import importlib.util
from argparse import Namespace
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_throughput", ROOT / "bench" / "bench_throughput.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _args(**kw) -> Namespace:
    base = dict(steps=1, frames=1, paper_crop=64, skip_2k=True, only=None)
    return Namespace(**{**base, **kw})


def test_demo_jobs_run_with_the_demo_models_window(bench):
    ckpt = ROOT / "resources" / "weights" / "tiny.pt"
    jobs = bench.jobs_for(ROOT, _args(only="train tiny,enhance 640x360"), ckpt)
    assert set(jobs) == {"train tiny samples/s", "enhance 640x360 frames/s"}
    assert jobs["train tiny samples/s"]["model"].get("frames") == 3  # the demo's tiny reads 3 frames
    for key, job in jobs.items():
        r = bench.run_child(ROOT, job, threads=1)
        assert r["per_cpu_s"] > 0 and r["per_wall_s"] > 0, key


def test_training_job_follows_any_window_length(bench):
    job = dict(bench.jobs_for(ROOT, _args(only="train tiny"), ROOT / "unused.pt")["train tiny samples/s"])
    for frames in (5, 7):  # the paper's window, and one neither preset uses
        job["model"] = dict(job["model"], frames=frames)
        job["crop"] = 64
        r = bench.run_child(ROOT, job, threads=1)
        assert r["per_wall_s"] > 0, frames
