"""Throughput of training and of the model's enhancement: this checkout against a landed commit.

Side by side in one run, alternating the two sides, a fresh process per measurement:

* **train**: one optimizer step (forward, L1 loss, backward, the side's Adam) of BVI-Mamba, the ``tiny``
  preset at the demo's ``train.batch_size`` and ``dataset.augment.crop`` and the ``paper`` preset
  at batch 1 and ``--paper-crop`` (default 128: 512² takes minutes per step on a CPU), both with
  the side's demo ``train.model`` options where its code has them (the snow cues, the gate), each
  side with its own code; samples per CPU second (and per wall second) of the step, after a warm-up.
* **enhance**: the model method (each side's ``model_method``, its own demo config's ``bvimamba``
  tile, overlap and batch; one checkpoint for both unless ``--peer-checkpoint``) over consecutive windows of a generated clip
  at 640×360 and 2048×1080, with each frame's features cached as in a real run; frames per CPU
  second and per wall second, after the first ``T // 2 + 1`` windows (warm-up: from then on each window brings one
  new frame, as everywhere in a video but its first frames).

The peer is ``--peer DIR`` (a checkout with ``src/``), else a ``git worktree`` of ``--peer-rev``
(default ``HEAD~1``; name the landed commit to compare with) made in a temporary folder and removed after.
``--threads`` torch threads per process (default 1, so per-CPU-second figures are what one core
gives and the two sides never oversubscribe the machine). Prints one line per figure last:
this checkout's median, the peer's median, the ratio.

    python bench/bench_throughput.py --peer-rev 4073364 [--repeats 3] [--frames 4] [--skip-2k]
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

CHILD = r"""
import json, os, resource, sys, time
import numpy as np, torch, torch.nn.functional as F
torch.set_num_threads(int(os.environ["BENCH_THREADS"]))
job = json.loads(sys.argv[1])
cpu = lambda: sum(resource.getrusage(resource.RUSAGE_SELF)[:2])
torch.manual_seed(0)
if job["what"] == "train":
    try:  # the allocator setting train() makes on the CPU, where a side has it
        from marinesnow.models.runtime import keep_freed_memory
    except ImportError:
        keep_freed_memory = lambda: None  # noqa: E731
    keep_freed_memory()
    from marinesnow.models.bvimamba import build_model
    try:  # the side's demo train.model options (the snow cues, the gate's settings) where it has them
        from marinesnow.models.presets import model_config
        model = build_model(model_config(job["preset"], job["model"])).train()
    except (ImportError, TypeError):
        model = build_model(job["preset"]).train()
    try:  # the side's own optimizer, as train() builds it
        from marinesnow.train.loop import adam
        opt = adam(model.parameters(), 1e-3)
    except ImportError:
        opt = torch.optim.Adam(model.parameters(), lr=1e-3)
    B, S = job["batch"], job["crop"]
    T = getattr(getattr(model, "config", None), "frames", 5)  # the model's own window (5 before it had one)
    x = torch.rand(B, T, 3, S, S) * 2 - 1
    y = torch.rand(B, 3, S, S) * 2 - 1
    def step():  # as train.loop's _step does it on the CPU
        loss = F.l1_loss(model(x).float(), y)
        opt.zero_grad(set_to_none=True); loss.backward(); opt.step()
    step()
    c0, w0 = cpu(), time.perf_counter()
    for _ in range(job["steps"]):
        step()
    c, w = cpu() - c0, time.perf_counter() - w0
    print(json.dumps({"per_cpu_s": B * job["steps"] / c, "per_wall_s": B * job["steps"] / w}))
else:
    try:
        from marinesnow.enhance.model import model_method
        from marinesnow.enhance.method import windows
    except ImportError:  # the layout before the per-stage subpackages
        from marinesnow.tiling import model_method
        from marinesnow.enhance import windows
    spec = dict(job["spec"], checkpoint=job["checkpoint"], device="cpu")
    spec.setdefault("cache", True)
    try:  # each side's own defaults for what the config leaves out (the frame border, ...)
        from marinesnow.enhance.registry import method_settings
        spec = method_settings("bvimamba", {"kind": "model", **spec})
    except ImportError:
        pass
    method = model_method("bvimamba", spec)
    h, w = job["h"], job["w"]
    rng = np.random.default_rng(0)
    n = method.window + job["frames"]
    frames = [(rng.random((h, w, 3)) * 255).astype(np.uint8) for _ in range(n)]
    it = windows(iter(frames), method.window, indices=True)
    for _ in range(method.window // 2 + 1):  # warm-up: from then on one new frame per window, as in a video
        idx, win = next(it)
        method(win, idx)
    c0, w0 = cpu(), time.perf_counter()
    for _ in range(job["frames"]):
        idx, win = next(it)
        method(win, idx)
    c, wall = cpu() - c0, time.perf_counter() - w0
    print(json.dumps({"per_cpu_s": job["frames"] / c, "per_wall_s": job["frames"] / wall}))
"""


def demo_config(root: Path) -> dict:
    return yaml.safe_load((root / "config" / "config.yaml").read_text())


def run_child(root: Path, job: dict, threads: int) -> dict:
    env = dict(os.environ, PYTHONPATH=str(root / "src"), BENCH_THREADS=str(threads),
               OMP_NUM_THREADS=str(threads), MKL_NUM_THREADS=str(threads))
    out = subprocess.run([sys.executable, "-c", CHILD, json.dumps(job)], env=env, cwd=root, capture_output=True,
                         text=True)
    if out.returncode:
        raise SystemExit(f"{root}: {job['what']} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def jobs_for(root: Path, args, checkpoint: Path) -> dict[str, dict]:
    cfg = demo_config(root)
    spec = {k: v for k, v in cfg["enhance"]["methods"]["bvimamba"].items() if k in ("tile", "overlap", "batch")}
    model = cfg["train"].get("model") or {}
    jobs = {
        "train tiny samples/s": dict(what="train", preset=cfg["train"]["preset"], batch=cfg["train"]["batch_size"],
                                     crop=cfg["dataset"]["augment"]["crop"], steps=args.steps, model=model),
        # the paper preset keeps the paper's 5-frame window whatever the demo's tiny model reads
        "train paper samples/s": dict(what="train", preset="paper", batch=1, crop=args.paper_crop,
                                      steps=max(1, args.steps // 2),
                                      model={k: v for k, v in model.items() if k != "frames"}),
        "enhance 640x360 frames/s": dict(what="enhance", spec=spec, checkpoint=str(checkpoint), h=360, w=640,
                                         frames=args.frames),
    }
    if not args.skip_2k:
        jobs["enhance 2048x1080 frames/s"] = dict(what="enhance", spec=spec, checkpoint=str(checkpoint),
                                                  h=1080, w=2048, frames=max(1, args.frames // 2))
    return {k: v for k, v in jobs.items() if not args.only or any(o in k for o in args.only.split(","))}


def checkpoint_for(args, tmp: Path) -> Path:
    if args.checkpoint:
        return Path(args.checkpoint)
    if (ROOT / "results/train/model.pt").exists():
        return ROOT / "results/train/model.pt"
    sys.path.insert(0, str(ROOT / "src"))
    from marinesnow.models.bvimamba import build_model
    from marinesnow.models.checkpoint import save_model

    path = tmp / "tiny.pt"
    save_model(build_model("tiny"), path)
    return path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--peer", type=Path, help="a checkout of the commit to compare with")
    ap.add_argument("--peer-rev", default="HEAD~1", help="else: a git worktree of this revision")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--steps", type=int, default=4, help="timed training steps per process")
    ap.add_argument("--paper-crop", type=int, default=128)
    ap.add_argument("--frames", type=int, default=4, help="timed frames per process at 640x360 (half at 2K)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--checkpoint", help="model for both sides (default results/train/model.pt, else a fresh tiny)")
    ap.add_argument("--peer-checkpoint", help="the peer's model, where its code cannot load this side's (its own "
                    "shipped weights, say: each side's demo model); default --checkpoint")
    ap.add_argument("--skip-2k", action="store_true", help="leave out 2048x1080 (about a minute per frame)")
    ap.add_argument("--only", help="comma-separated substrings of the figures to run")
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        args.checkpoint = checkpoint_for(args, tmp)
        peer, worktree = args.peer, None
        if peer is None:
            worktree = tmp / "peer"
            subprocess.run(["git", "worktree", "add", "--detach", str(worktree), args.peer_rev], cwd=ROOT,
                           check=True, capture_output=True)
            peer = worktree
        try:
            sides = {"this": ROOT, "peer": peer}
            ckpt = {"this": args.checkpoint, "peer": Path(args.peer_checkpoint or args.checkpoint)}
            jobs = {s: jobs_for(r, args, ckpt[s]) for s, r in sides.items()}
            res: dict = {s: {k: [] for k in jobs[s]} for s in sides}
            for rep in range(args.repeats):
                for key in jobs["this"]:
                    for s in (("this", "peer") if rep % 2 == 0 else ("peer", "this")):
                        r = run_child(sides[s], jobs[s][key], args.threads)
                        res[s][key].append(r)
                        print(f"[{rep + 1}/{args.repeats}] {s:4s} {key}: {r['per_cpu_s']:.3f} per CPU s, "
                              f"{r['per_wall_s']:.3f} per wall s", flush=True)
        finally:
            if worktree is not None:
                subprocess.run(["git", "worktree", "remove", "--force", str(worktree)], cwd=ROOT, check=False)
        print(f"\nload average {os.getloadavg()[0]:.2f}; {args.threads} thread(s) per process; peer {args.peer or args.peer_rev}")
        print(f"this config: {jobs['this']}\npeer config: {jobs['peer']}")
        for key in jobs["this"]:
            for unit in ("per_cpu_s", "per_wall_s"):
                a = statistics.median(r[unit] for r in res["this"][key])
                b = statistics.median(r[unit] for r in res["peer"][key])
                print(f"{key} ({unit.replace('_', ' ')}): this {a:.3f} | peer {b:.3f} | {a / b:.2f}x")


if __name__ == "__main__":
    main()
