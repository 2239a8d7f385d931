"""Training BVI-Mamba on (snowy frames, clean centre frame) pairs.

:func:`train` takes any pair of torch Datasets yielding ``(frames, clean)``: ``frames``
``(T, 3, H, W)`` and ``clean`` ``(3, H, W)``, uint8 or float in ``value_range`` (default
[-1, 1]; the pair dataset of :mod:`marinesnow.data` gives [0, 1]). The paper's recipe: L1
loss, Adam at 1e-4, 512×512 patches of 5 frames; AMP on CUDA; several GPUs with torchrun
(one process per GPU, DistributedDataParallel).

Outputs in ``out_dir``:

* ``log.csv`` — one row per step: ``step, epoch, loss, lr, samples_per_s``, and at every
  validation ``val_psnr, val_ssim`` (the model on the test split) beside ``input_psnr,
  input_ssim`` (the snowy centre frame, the bar to beat);
* ``checkpoints/step_XXXXXXXX.pt`` — every ``checkpoint_every`` steps, atomically: model,
  optimizer, scaler, step, RNG states, model and training config;
* ``model.pt`` — the final model (see :func:`marinesnow.models.checkpoint.load_model`);
* ``summary.json`` — the run's figures (time, rate, parameters, final validation).

Resuming continues exactly: the batch order of epoch ``e`` is a permutation seeded by
``(seed, e)``, the dataset is told the epoch (``set_epoch``), and the model, optimizer and
RNG states come from the checkpoint, so the loss curve equals that of a run that was never
interrupted (given a dataset whose item ``i`` depends only on ``i`` and the epoch, as
:class:`marinesnow.data.PairDataset`'s do).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import hashlib
import json
import logging
import os
import random
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from .errors import UserError
from .models.bvimamba import BVIMamba, count_parameters
from .models.checkpoint import (checkpoint_path, checkpoints, load_checkpoint, model_state, prune_checkpoints,
                                save_checkpoint, save_model)
from .models.presets import model_config

log = logging.getLogger("marinesnow.train")

LOG_FIELDS = ["step", "epoch", "loss", "lr", "samples_per_s", "val_psnr", "val_ssim", "input_psnr", "input_ssim"]


@dataclass
class TrainConfig:
    """The ``train:`` section of the config (see the schema for each key)."""

    preset: str = "paper"
    model: dict = field(default_factory=dict)
    steps: int | None = 100000
    epochs: int | None = None
    batch_size: int = 1
    lr: float = 1e-4
    betas: tuple = (0.9, 0.999)
    patch: int = 512
    hflip: bool = True
    vflip: bool = True
    val_every: int = 1000
    val_items: int | None = None
    val_patch: int | None = None
    checkpoint_every: int = 1000
    keep_checkpoints: int = 2
    workers: int = 0
    seed: int = 0
    device: str = "auto"
    amp: bool = True
    gpus: int = 1
    threads: int | None = None
    scan_backend: str = "auto"

    #: keys that change what a run computes; a checkpoint resumes only a run with the same ones
    IDENTITY = ("preset", "model", "batch_size", "lr", "betas", "patch", "hflip", "vflip", "seed", "gpus", "amp")

    #: keys of the config's train section that are for the workflow manager, not the loop
    RESOURCE_KEYS = ("mem_mb", "runtime")

    @classmethod
    def from_dict(cls, d: dict | None, where: str = "train") -> "TrainConfig":
        d = {k: v for k, v in (d or {}).items() if k not in cls.RESOURCE_KEYS}
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise UserError(where, f"unknown keys {unknown}")
        if "betas" in d:
            d["betas"] = tuple(d["betas"])
        cfg = cls(**d)
        if (cfg.steps is None) == (cfg.epochs is None):
            raise UserError(where, "give exactly one of 'steps' and 'epochs'")
        model_config(cfg.preset, cfg.model, where=f"{where}.preset/model")  # fails early if bad
        return cfg

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["betas"] = list(self.betas)
        return d

    def fingerprint(self, data_id: str = "") -> str:
        ident = {k: self.to_dict()[k] for k in self.IDENTITY}
        text = json.dumps({"train": ident, "data": data_id}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


# --------------------------------------------------------------------------- tensors


def to_model_range(x: torch.Tensor, value_range=(-1.0, 1.0)) -> torch.Tensor:
    """uint8 (0…255) or float in ``value_range`` → float32 in [-1, 1]."""
    if x.dtype == torch.uint8:
        return x.float().div_(127.5).sub_(1.0)
    lo, hi = value_range
    x = x.float()
    if (lo, hi) == (-1.0, 1.0):
        return x
    return (x - lo) * (2.0 / (hi - lo)) - 1.0


def to_uint8_images(x: torch.Tensor) -> np.ndarray:
    """``(B, 3, H, W)`` in [-1, 1] → ``(B, H, W, 3)`` uint8 (clamped, rounded)."""
    x = ((x.detach().float().clamp(-1, 1) + 1) * 127.5).round().to(torch.uint8)
    return x.permute(0, 2, 3, 1).cpu().numpy()


# --------------------------------------------------------------------------- setup


def _resolve_device(cfg: TrainConfig, local_rank: int) -> torch.device:
    if cfg.device == "auto":
        return torch.device(f"cuda:{local_rank}") if torch.cuda.is_available() else torch.device("cpu")
    dev = torch.device(cfg.device)
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise UserError("train.device", f"{cfg.device!r} asked for, but CUDA is not available here")
        dev = torch.device(f"cuda:{local_rank}")
    return dev


def _distributed(cfg: TrainConfig) -> tuple[int, int, torch.device]:
    """``(rank, world_size, device)``; under torchrun, starts the process group.

    One process per GPU (``cuda:LOCAL_RANK``, NCCL), or, with ``device: cpu``, several CPU
    processes (gloo): the same DDP code path, which is how the tests check it without a GPU.
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0")) if world > 1 else 0
    device = _resolve_device(cfg, local_rank)
    if world <= 1:
        return 0, 1, device
    import torch.distributed as dist

    if device.type == "cuda":
        torch.cuda.set_device(device)
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
    return dist.get_rank(), world, device


def _rng_state() -> dict:
    st = {"torch": torch.get_rng_state(), "python": list(random.getstate()[1]),
          "python_pos": random.getstate()[2], "numpy": np.random.get_state()[1].tolist(),
          "numpy_pos": int(np.random.get_state()[2])}
    if torch.cuda.is_available():
        st["cuda"] = torch.cuda.get_rng_state_all()
    return st


def _set_rng_state(st: dict) -> None:
    torch.set_rng_state(st["torch"])
    random.setstate((3, tuple(st["python"]), st["python_pos"]))
    np.random.set_state(("MT19937", np.array(st["numpy"], dtype=np.uint32), st["numpy_pos"], 0, 0.0))
    if "cuda" in st and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(st["cuda"])


def _epoch_order(n: int, seed: int, epoch: int) -> torch.Tensor:
    g = torch.Generator().manual_seed((seed * 1_000_003 + epoch) % (2**63))
    return torch.randperm(n, generator=g)


# --------------------------------------------------------------------------- the CSV log


class _CsvLog:
    """``log.csv``: rows appended and flushed as they come; on resume, cut back to the checkpoint."""

    def __init__(self, path: Path, resume_step: int | None, backup: Path | None = None):
        self.path = path
        kept = []
        # the copy beside the checkpoints survives a workflow manager deleting the outputs
        source = path if path.exists() else backup
        if resume_step is not None and source is not None and source.exists():
            with source.open(newline="") as f:
                kept = [r for r in csv.DictReader(f) if int(r["step"]) <= resume_step]
        tmp = path.with_name(f".{path.name}.tmp")
        with tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, LOG_FIELDS)
            w.writeheader()
            w.writerows(kept)
        os.replace(tmp, path)
        self.f = path.open("a", newline="")
        self.w = csv.DictWriter(self.f, LOG_FIELDS)

    def write(self, row: dict) -> None:
        self.w.writerow({k: row.get(k, "") for k in LOG_FIELDS})
        self.f.flush()

    def close(self) -> None:
        self.f.close()


def _copy_atomic(src: Path, dst: Path) -> None:
    import shutil

    tmp = dst.with_name(f".{dst.name}.tmp")
    shutil.copyfile(src, tmp)
    os.replace(tmp, dst)


def read_log(path: str | os.PathLike) -> list[dict]:
    """The rows of a ``log.csv``, numbers as floats (empty cells as None)."""
    with Path(path).open(newline="") as f:
        return [{k: (float(v) if v not in ("", None) else None) for k, v in r.items()} for r in csv.DictReader(f)]


# --------------------------------------------------------------------------- validation


@torch.no_grad()
def evaluate(model: torch.nn.Module, dataset, value_range=(-1.0, 1.0), device="cpu", items: int | None = None,
             amp_dtype=None) -> dict:
    """Mean PSNR/SSIM (uint8, as the enhanced video will be) of the model's output and of the
    snowy centre frame against the clean frame, over the first ``items`` items of ``dataset``."""
    from .metrics.groundtruth import psnr, ssim

    was_training = model.training
    model.eval()
    n = len(dataset) if items is None else min(items, len(dataset))
    out = {"val_psnr": [], "val_ssim": [], "input_psnr": [], "input_ssim": []}
    device = torch.device(device)
    for i in range(n):
        frames, clean = dataset[i]
        x = to_model_range(frames, value_range).unsqueeze(0).to(device)
        with torch.autocast(device.type, dtype=amp_dtype, enabled=amp_dtype is not None):
            pred = model(x)
        ref = to_uint8_images(to_model_range(clean, value_range).unsqueeze(0))[0]
        for key, img in (("val", to_uint8_images(pred.float())[0]), ("input", to_uint8_images(x[:, x.shape[1] // 2])[0])):
            out[f"{key}_psnr"].append(min(psnr(img, ref), 100.0))
            out[f"{key}_ssim"].append(ssim(img, ref) if min(img.shape[:2]) > 11 else float("nan"))
    model.train(was_training)
    return {k: float(np.mean(v)) if v else float("nan") for k, v in out.items()}


# --------------------------------------------------------------------------- the loop


def train(train_ds, val_ds, out_dir: str | os.PathLike, cfg: TrainConfig, *, value_range=(-1.0, 1.0),
          resume: bool | str = False, data_id: str = "", progress: bool = True) -> dict:
    """Train, validate, checkpoint; return the summary (also written to ``summary.json``).

    ``resume``: False (start afresh), True (continue from the newest checkpoint; an error if
    there is none) or ``"auto"`` (continue if a checkpoint of the same run exists — same
    :meth:`TrainConfig.fingerprint` with ``data_id`` — else start afresh, clearing stale ones).
    """
    from tqdm import tqdm

    out = Path(out_dir)
    ckdir = out / "checkpoints"
    out.mkdir(parents=True, exist_ok=True)
    rank, world, device = _distributed(cfg)
    if cfg.threads:
        torch.set_num_threads(int(cfg.threads))
    fingerprint = cfg.fingerprint(data_id)

    state = None
    if resume:
        found = checkpoints(ckdir)
        if found:
            state = load_checkpoint(found[-1][1])
            if state.get("fingerprint") != fingerprint:
                if resume is True:
                    raise UserError(found[-1][1], "was written by a run with another config or dataset; "
                                                  "start afresh (without --resume) or restore that config")
                state = None
        elif resume is True:
            raise UserError(ckdir, "has no checkpoint to resume from")
    if world > 1:
        torch.distributed.barrier()  # every rank has read its checkpoint before rank 0 clears stale ones
    if state is None and rank == 0:
        for _, p in checkpoints(ckdir):
            p.unlink()

    torch.manual_seed(cfg.seed)
    random.seed(cfg.seed)
    np.random.seed(cfg.seed % 2**32)
    mcfg = model_config(cfg.preset, cfg.model)
    model = BVIMamba(mcfg, cfg.scan_backend).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, betas=tuple(cfg.betas))
    amp_dtype = None
    if cfg.amp and device.type == "cuda":
        amp_dtype = torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
    scaler = torch.amp.GradScaler("cuda", enabled=amp_dtype == torch.float16)
    step = 0
    if state is not None:
        model.load_state_dict(state["state_dict"])
        opt.load_state_dict(state["optimizer"])
        scaler.load_state_dict(state["scaler"])
        step = int(state["step"])
        _set_rng_state(state["rng"])
        log.info("resuming from step %d (%s)", step, checkpoints(ckdir)[-1][1])
    net = model
    if world > 1:
        net = torch.nn.parallel.DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda" else None)

    n = len(train_ds)
    per_epoch = n // (cfg.batch_size * world)
    if per_epoch < 1:
        raise UserError("train.batch_size", f"{cfg.batch_size} × {world} GPU(s) is more than the {n} training pairs")
    total = cfg.steps if cfg.steps is not None else cfg.epochs * per_epoch
    csv_log = _CsvLog(out / "log.csv", step if state is not None else None, ckdir / "log.csv") if rank == 0 else None
    params = count_parameters(model)
    if rank == 0:
        log.info("BVI-Mamba %s: %d parameters; %d training pairs, %d per step, %d steps/epoch, %d steps; %s%s",
                 cfg.preset, params, n, cfg.batch_size * world, per_epoch, total, device,
                 f" ({world} processes)" if world > 1 else "")
    bar = tqdm(total=total, initial=step, desc="train", unit="step", disable=not progress or rank != 0,
               dynamic_ncols=True, file=sys.stderr)
    last_val: dict = {}
    rates: list[float] = []
    t_start = time.perf_counter()
    net.train()
    try:
        while step < total:
            epoch, k = divmod(step, per_epoch)
            if hasattr(train_ds, "set_epoch"):
                train_ds.set_epoch(epoch)
            order = _epoch_order(n, cfg.seed, epoch)
            gb = cfg.batch_size * world
            batches = [order[i * gb + rank * cfg.batch_size: i * gb + (rank + 1) * cfg.batch_size].tolist()
                       for i in range(k, per_epoch)]
            loader = torch.utils.data.DataLoader(
                train_ds, batch_sampler=batches, num_workers=cfg.workers, pin_memory=device.type == "cuda",
                generator=torch.Generator().manual_seed(cfg.seed * 7919 + epoch))
            t0 = time.perf_counter()
            for frames, clean in loader:
                x = to_model_range(frames, value_range).to(device, non_blocking=True)
                y = to_model_range(clean, value_range).to(device, non_blocking=True)
                with torch.autocast(device.type, dtype=amp_dtype, enabled=amp_dtype is not None):
                    pred = net(x)
                loss = F.l1_loss(pred.float(), y)
                if not torch.isfinite(loss):
                    raise FloatingPointError(f"loss became {loss.item()} at step {step + 1}")
                opt.zero_grad(set_to_none=True)
                scaler.scale(loss).backward()
                scaler.step(opt)
                scaler.update()
                step += 1
                lv = loss.detach()
                if world > 1:
                    torch.distributed.all_reduce(lv)
                    lv = lv / world
                t1 = time.perf_counter()
                rate = gb / max(t1 - t0, 1e-9)
                t0 = t1
                rates.append(rate)
                row = {"step": step, "epoch": epoch, "loss": f"{lv.item():.8g}", "lr": f"{opt.param_groups[0]['lr']:.6g}",
                       "samples_per_s": f"{rate:.4g}"}
                if val_ds is not None and cfg.val_every and (step % cfg.val_every == 0 or step == total):
                    if rank == 0:
                        # intermediate validations may use a subset; the last one uses all of it
                        items = None if step == total else cfg.val_items
                        last_val = evaluate(model, val_ds, value_range, device, items, amp_dtype)
                        row.update({kk: f"{v:.6g}" for kk, v in last_val.items()})
                        log.info("step %d: loss %.4f; test split PSNR %.2f dB (snowy input %.2f), SSIM %.4f (%.4f)",
                                 step, lv.item(), last_val["val_psnr"], last_val["input_psnr"], last_val["val_ssim"],
                                 last_val["input_ssim"])
                    if world > 1:
                        torch.distributed.barrier()
                    t0 = time.perf_counter()  # validation is not training time
                if rank == 0:
                    csv_log.write(row)
                    if cfg.checkpoint_every and (step % cfg.checkpoint_every == 0 or step == total):
                        save_checkpoint(checkpoint_path(ckdir, step), {
                            **model_state(model), "optimizer": opt.state_dict(), "scaler": scaler.state_dict(),
                            "step": step, "epoch": epoch, "rng": _rng_state(), "train_config": cfg.to_dict(),
                            "fingerprint": fingerprint})
                        prune_checkpoints(ckdir, cfg.keep_checkpoints)
                        _copy_atomic(out / "log.csv", ckdir / "log.csv")
                bar.update(1)
                bar.set_postfix(loss=f"{lv.item():.4f}", rate=f"{rate:.2f}/s")
                if step >= total:
                    break
    finally:
        bar.close()
        if csv_log is not None:
            csv_log.close()
    elapsed = time.perf_counter() - t_start
    summary = {
        "preset": cfg.preset, "model_config": mcfg.to_dict(), "parameters": params, "steps": step,
        "epochs": step / per_epoch, "training_pairs": n, "device": str(device), "processes": world,
        "train_seconds": elapsed, "median_samples_per_s": float(np.median(rates)) if rates else None,
        **{k: v for k, v in last_val.items()},
    }
    if last_val:
        summary["psnr_gain_db"] = last_val["val_psnr"] - last_val["input_psnr"]
    if rank == 0:
        save_model(model, out / "model.pt", meta={"train_config": cfg.to_dict(), **{k: v for k, v in summary.items()
                                                                                    if k != "model_config"}})
        from .video import write_json

        write_json(out / "summary.json", summary)
    if world > 1:
        torch.distributed.barrier()
    return summary


# --------------------------------------------------------------------------- from the pipeline


def pair_datasets(summary: str | os.PathLike, cfg: TrainConfig, root: str | os.PathLike | None = None):
    """The train and test splits of the dataset that ``summary.json`` describes, for ``cfg``."""
    from .data import PairDataset

    frames = model_config(cfg.preset, cfg.model).frames
    train_ds = PairDataset.from_summary(summary, "train", root=root, frames=frames, crop=cfg.patch,
                                        hflip=cfg.hflip, vflip=cfg.vflip, seed=cfg.seed)
    val_ds = PairDataset.from_summary(summary, "test", root=root, frames=frames, crop=cfg.val_patch, seed=cfg.seed)
    return train_ds, val_ds


def data_id(summary: str | os.PathLike) -> str:
    """A short hash of the dataset summary (so a checkpoint of another dataset is not resumed)."""
    return hashlib.sha256(Path(summary).read_bytes()).hexdigest()[:16]


def train_from_summary(summary: str | os.PathLike, out_dir: str | os.PathLike, cfg: TrainConfig,
                       resume: bool | str = False, progress: bool = True, root=None) -> dict:
    train_ds, val_ds = pair_datasets(summary, cfg, root)
    if len(val_ds) == 0:
        val_ds = None
    # PairDataset gives floats in [0, 1]
    return train(train_ds, val_ds, out_dir, cfg, value_range=(0.0, 1.0), resume=resume, data_id=data_id(summary),
                 progress=progress)


def train_rule(summary, out_dir, section: dict, augment: dict, val_patch=None, seed: int = 0,
               threads: int | None = None) -> dict:
    """The ``train`` rule: the config's train section, with the crop and flips of
    ``dataset.augment``; resumes a compatible checkpoint; torchrun when ``gpus > 1``."""
    d = dict(section)
    d.update(patch=augment.get("crop") or d.get("patch", TrainConfig.patch), hflip=bool(augment.get("hflip", False)),
             vflip=bool(augment.get("vflip", False)), val_patch=val_patch, seed=seed)
    if threads and not d.get("threads"):
        d["threads"] = threads
    cfg = TrainConfig.from_dict(d, where="train")
    out = Path(out_dir)
    if cfg.gpus > 1:
        import subprocess

        import yaml

        out.mkdir(parents=True, exist_ok=True)
        cfg_file = out / ".train_config.yaml"
        cfg_file.write_text(yaml.safe_dump({"train": cfg.to_dict()}))
        cmd = torchrun_command(cfg.gpus, ["train", "--dataset", str(summary), "--out", str(out),
                                          "--config", str(cfg_file), "--resume-auto", "-q"])
        log.info("running %s", " ".join(cmd))
        rc = subprocess.call(cmd)
        if rc != 0:
            raise UserError("train", f"torchrun exited with status {rc} (see the log above)")
        return json.loads((out / "summary.json").read_text())
    return train_from_summary(summary, out, cfg, resume="auto")


def torchrun_command(gpus: int, argv: list[str]) -> list[str]:
    """The command that runs ``marinesnow <argv>`` once per GPU under torchrun."""
    return [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={gpus}",
            "-m", "marinesnow.cli", *argv]


# --------------------------------------------------------------------------- CLI


def _cli(args: argparse.Namespace) -> None:
    base = {}
    if args.config:
        from .config import load_yaml

        doc = load_yaml(args.config)
        base = dict(doc.get("train") or {})
        augment = (doc.get("dataset") or {}).get("augment") or {}
        if augment:  # the pipeline's crop and flips, as the train rule uses them
            base.update(patch=augment.get("crop") or base.get("patch", TrainConfig.patch),
                        hflip=bool(augment.get("hflip", False)), vflip=bool(augment.get("vflip", False)))
    overrides = {k: v for k, v in {
        "preset": args.preset, "steps": args.steps, "epochs": args.epochs, "batch_size": args.batch_size,
        "lr": args.lr, "patch": args.patch, "val_every": args.val_every, "checkpoint_every": args.checkpoint_every,
        "workers": args.workers, "device": args.device, "seed": args.seed, "gpus": args.gpus,
        "threads": args.threads, "scan_backend": args.scan_backend}.items() if v is not None}
    if args.epochs is not None:
        overrides["steps"] = None
    elif args.steps is not None:
        overrides["epochs"] = None
    if args.no_amp:
        overrides["amp"] = False
    d = {**base, **overrides}
    if d.get("steps") is None and d.get("epochs") is None:
        d["steps"] = TrainConfig.steps
    cfg = TrainConfig.from_dict(d, where=args.config or "train")
    if cfg.gpus > 1 and int(os.environ.get("WORLD_SIZE", "1")) == 1:
        import subprocess

        raise SystemExit(subprocess.call(torchrun_command(cfg.gpus, sys.argv[1:])))
    resume = True if args.resume else ("auto" if args.resume_auto else False)
    s = train_from_summary(args.dataset, args.out, cfg, resume=resume, progress=not args.quiet)
    if int(os.environ.get("RANK", "0")) == 0:
        gain = s.get("psnr_gain_db")
        print(f"{args.out}/model.pt: {s['steps']} steps in {s['train_seconds']:.0f} s"
              + (f"; test PSNR {s['val_psnr']:.2f} dB vs snowy {s['input_psnr']:.2f} ({gain:+.2f} dB)" if gain is not None
                 else ""))


def add_parser(subparsers) -> None:
    """Register ``marinesnow train``."""
    p = subparsers.add_parser("train", help="train BVI-Mamba on a pair dataset (dataset summary.json)")
    p.add_argument("--dataset", required=True, help="the dataset's summary.json (from the dataset rule)")
    p.add_argument("--out", required=True, help="output folder: model.pt, log.csv, summary.json, checkpoints/")
    p.add_argument("--config", help="a config YAML whose 'train:' section is the base (flags override it)")
    p.add_argument("--preset", help="model preset: paper or tiny")
    p.add_argument("--steps", type=int)
    p.add_argument("--epochs", type=int)
    p.add_argument("--batch-size", type=int)
    p.add_argument("--lr", type=float)
    p.add_argument("--patch", type=int, help="training crop size in pixels")
    p.add_argument("--val-every", type=int)
    p.add_argument("--checkpoint-every", type=int)
    p.add_argument("--workers", type=int, help="DataLoader worker processes")
    p.add_argument("--device", help="auto, cpu, cuda")
    p.add_argument("--gpus", type=int, help="GPUs (> 1 runs under torchrun with DDP)")
    p.add_argument("--threads", type=int, help="CPU threads for torch")
    p.add_argument("--seed", type=int)
    p.add_argument("--scan-backend", choices=["auto", "chunked", "reference", "mamba_ssm"])
    p.add_argument("--no-amp", action="store_true", help="no mixed precision on CUDA")
    p.add_argument("--resume", action="store_true", help="continue from the newest checkpoint in OUT/checkpoints")
    p.add_argument("--resume-auto", action="store_true",
                   help="resume if OUT/checkpoints holds a checkpoint of this config and dataset, else start afresh")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cli)
