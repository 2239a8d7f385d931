"""Which model knobs buy throughput: candidate ``tiny`` designs against the 5-frame one.

Issue 16 asks for the model's training and enhancement at 2x; profiling put two thirds of a
frame's time in the alignment (PCD of every frame of the window to the centre one), so the
remaining speed lies in the design, not in a kernel. This times existing ``train.model`` knobs
(``frames``, ``deformable_groups``, ``reconstruct_blocks``) with random weights, every design
with the shipped design's gate options (the demo's ``train.model``), and prints each against
the tiny preset's own design (``frames 5, groups 2``: the weights shipped before 2026-12-25; the
3-frame design ships since), measured side by side in one run:

* **enhance**: CPU seconds a frame of the model method as the workflow runs it (streaming
  windows of a generated 640x360 clip, each frame's features cached), one torch thread;
* **train**: wall seconds of one optimizer step (the demo's loss, batch and crop), ``--threads``
  torch threads (default 2, as the demo's ``train``).

Each figure is the median of ``--repeats`` fresh processes (alternating the designs), each the
median of its own steps or frames. Random weights time the same operators as trained ones
(the native DCN samples every tap whatever the offsets). A faster design needs new
pre-training before it can ship: the figures say what it would buy, not what it would cost.

    .venv/bin/python bench/bench_designs.py [--repeats 3] [--frames 6] [--steps 5]

Measured 2026-12-24 on the 2-core EPYC (quiet, one process per design): enhance 2.28 s a frame
shipped, 1.30 at frames 3 (1.76x), 1.85 at groups 1 (1.24x), 1.20 at frames 3, groups 1,
reconstruct 1 (1.90x); the train step 0.97 s, 0.63 at frames 3 (1.54x), 0.53 at frames 3,
groups 1, reconstruct 1 (1.84x). bf16 autocast is no option on this CPU (no AVX-512 BF16 or
AMX): an 8 -> 54 offset conv at 672x384 took 32x as long as in fp32. The hosts differ between
days: on 2026-12-25's (with avx512_bf16) a 16 -> 216 offset conv at 128² was 1.47x faster under
bf16 autocast (37.4 -> 25.5 ms forward and backward), yet the whole paper-preset step slower
(1.81, 1.80 s against 1.67, 1.72 s in fp32): compare figures within one run only.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
DESIGNS = {  # the first is the base of the speed-ups
    "frames 5, groups 2 (preset)": {"frames": 5},
    "frames 3 (shipped)": {"frames": 3},
    "groups 1": {"frames": 5, "deformable_groups": 1},
    "frames 3, groups 1": {"frames": 3, "deformable_groups": 1},
    "frames 3, groups 1, reconstruct 1": {"frames": 3, "deformable_groups": 1, "reconstruct_blocks": 1},
}

CHILD = r"""
import json, statistics, sys, time
import numpy as np, torch
from marinesnow.models.bvimamba import build_model
from marinesnow.models.checkpoint import save_model
from marinesnow.models.presets import model_config
from marinesnow.train.config import TrainConfig
from marinesnow.train.loss import training_loss

job = json.loads(sys.argv[1])
torch.manual_seed(0)
model = build_model(model_config("tiny", job["model"]))
with torch.no_grad():
    for p in model.parameters():  # non-zero everywhere (the offset convs start at zero)
        p.normal_(0, 0.05)
if job["what"] == "enhance":
    from marinesnow.enhance.method import windows
    from marinesnow.enhance.model import model_method
    from marinesnow.enhance.registry import method_settings

    torch.set_num_threads(1)
    save_model(model, job["checkpoint"])
    spec = method_settings("bvimamba", {**job["enhance"], "kind": "model", "checkpoint": job["checkpoint"],
                                        "device": "cpu"})
    method = model_method("bvimamba", spec)
    rng = np.random.default_rng(0)
    clip = [(rng.random((360, 640, 3)) * 255).astype(np.uint8) for _ in range(job["n"] + method.window + 2)]
    it = windows(iter(clip), method.window, indices=True)
    for _ in range(method.window // 2 + 1):  # warm-up: from here on each window brings one new frame
        method(*next(it)[::-1])
    ts = []
    for _ in range(job["n"]):
        idx, win = next(it)
        t0 = time.process_time()
        method(win, idx)
        ts.append(time.process_time() - t0)
else:
    torch.set_num_threads(job["threads"])
    T = model.config.frames
    opt = torch.optim.Adam(model.parameters(), 1e-4)
    loss_cfg = TrainConfig.from_config({"train": {"loss": job["loss"]}}).loss
    x = torch.rand(job["batch"], T, 3, job["crop"], job["crop"]) * 2 - 1
    y = x[:, T // 2].clone()

    def step():
        pred, logit, restored = model(x, return_restored=True)
        loss, _ = training_loss(pred, y, x[:, T // 2], logit, loss_cfg, restored)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    step()
    ts = []
    for _ in range(job["n"]):
        t0 = time.perf_counter()
        step()
        ts.append(time.perf_counter() - t0)
print(json.dumps(statistics.median(ts)))
"""


def demo_settings() -> dict:
    cfg = yaml.safe_load((ROOT / "config" / "config.yaml").read_text())
    train = cfg["train"]
    return {"model": dict(train.get("model") or {}), "loss": dict(train.get("loss") or {}),
            "batch": int(train["batch_size"]), "crop": int(cfg["dataset"]["augment"]["crop"]),
            "enhance": {k: v for k, v in cfg["enhance"]["methods"]["bvimamba"].items() if k in ("tile", "overlap", "batch")}}


def run(job: dict) -> float:
    out = subprocess.run([sys.executable, "-c", CHILD, json.dumps(job)], capture_output=True, text=True,
                         env={**os.environ, "PYTHONPATH": str(ROOT / "src")})
    if out.returncode:
        raise SystemExit(f"bench_designs: a {job['what']} child failed:\n{out.stderr[-2000:]}")
    return float(out.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--frames", type=int, default=6, help="timed frames per enhance process")
    ap.add_argument("--steps", type=int, default=5, help="timed steps per train process")
    ap.add_argument("--threads", type=int, default=2, help="torch threads of the train step")
    args = ap.parse_args(argv)
    demo = demo_settings()
    times: dict[tuple[str, str], list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):
            for what in ("enhance", "train"):
                for i, (name, knobs) in enumerate(DESIGNS.items()):
                    job = {**demo, "what": what, "model": {**demo["model"], **knobs}, "threads": args.threads,
                           "n": args.frames if what == "enhance" else args.steps,
                           "checkpoint": str(Path(tmp) / f"design{i}.pt")}
                    times.setdefault((what, name), []).append(run(job))
            print(f"repeat {r + 1}/{args.repeats} done", file=sys.stderr)
    base = {what: statistics.median(times[(what, next(iter(DESIGNS)))]) for what in ("enhance", "train")}
    print(f"{'design':36s} {'enhance CPU s/frame':>20s} {'speed-up':>9s} {'train s/step':>13s} {'speed-up':>9s}")
    for name in DESIGNS:
        e, t = statistics.median(times[("enhance", name)]), statistics.median(times[("train", name)])
        print(f"{name:36s} {e:20.3f} {base['enhance'] / e:8.2f}x {t:13.3f} {base['train'] / t:8.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
