"""Training BVI-Mamba on (snowy frames, clean centre frame) pairs.

:func:`train` takes any pair of torch Datasets yielding ``(frames, clean)``: ``frames``
``(T, 3, H, W)`` and ``clean`` ``(3, H, W)``, uint8 or float in ``value_range`` (default
[-1, 1]; the pair dataset of :mod:`marinesnow.dataset.pairs` gives [0, 1]). The paper's recipe: L1
loss, Adam at 1e-4, 512×512 patches of 5 frames; AMP on CUDA; several GPUs with torchrun
(one process per GPU, DistributedDataParallel).

Outputs in ``out_dir``:

* ``log.csv`` — one row per step (flushed to ``.log.tmpPID.csv`` as it comes, renamed when the
  run completes): ``step, epoch, loss, lr, samples_per_s``, and at every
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
:class:`marinesnow.dataset.pairs.PairDataset`'s do).
"""

from __future__ import annotations

import logging
import os
import random
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from ..errors import UserError
from ..models.bvimamba import BVIMamba, count_parameters
from ..models.checkpoint import (
    checkpoint_path,
    checkpoints,
    load_checkpoint,
    model_state,
    prune_checkpoints,
    save_checkpoint,
    save_model,
)
from ..models.diagnostics import DIVERGED_PX, alignment_offsets, diverged
from ..models.presets import model_config
from ..models.runtime import keep_freed_memory
from ..models.weights import resolve_init
from ..outputs import write_json
from .config import TrainConfig
from .ddp import distributed
from .log import CsvLog
from .loss import training_loss
from .state import copy_atomic, epoch_order, rng_state, set_rng_state

log = logging.getLogger("marinesnow.train")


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


# --------------------------------------------------------------------------- validation


@torch.no_grad()
def evaluate(model: torch.nn.Module, dataset, value_range=(-1.0, 1.0), device="cpu", items: int | None = None,
             amp_dtype=None) -> dict:
    """Mean PSNR/SSIM (uint8, as the enhanced video will be) of the model's output and of the
    snowy centre frame against the clean frame, over the first ``items`` items of ``dataset``."""
    from ..metrics.groundtruth import psnr, ssim  # noqa: PLC0415 (metrics pulls in OpenCV)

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


def adam(params, lr: float, betas=(0.9, 0.999)) -> torch.optim.Adam:
    """The paper's optimizer, Adam, as one fused kernel over all parameters (``fused=True``, on the
    CPU since torch 2.4): the default per-tensor loop paid Python and dispatch per parameter
    tensor (2,360 in the paper preset), 114 ms a step against 19 ms fused on this machine, 7 % of
    a paper-preset training step at 128² (tiny: 16.7 against 2.8 ms). The same update, to float
    rounding."""
    return torch.optim.Adam(params, lr=lr, betas=betas, fused=True)


@dataclass
class _Run:
    """The state of one run: the model, its optimizer and loss scaler, where it stands."""

    model: torch.nn.Module
    net: torch.nn.Module  # the model, or its DDP wrapper
    opt: torch.optim.Optimizer
    scaler: torch.amp.GradScaler
    amp_dtype: torch.dtype | None
    device: torch.device
    rank: int
    world: int
    step: int = 0


def _resume_state(cfg: TrainConfig, ckdir: Path, fingerprint: str, resume: bool | str, rank: int, world: int):
    """The checkpoint to continue from, or None; clears stale checkpoints when starting afresh."""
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
    return state


def _start(cfg: TrainConfig, state: dict | None, rank: int, world: int, device: torch.device) -> _Run:
    torch.manual_seed(cfg.seed)
    random.seed(cfg.seed)
    np.random.seed(cfg.seed % 2**32)
    model = BVIMamba(model_config(cfg.preset, cfg.model), cfg.scan_backend).to(device)
    opt = adam(model.parameters(), cfg.lr, tuple(cfg.betas))
    amp_dtype = None
    if cfg.amp and device.type == "cuda":
        amp_dtype = torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
    scaler = torch.amp.GradScaler("cuda", enabled=amp_dtype == torch.float16)
    run = _Run(model, model, opt, scaler, amp_dtype, device, rank, world)
    if state is None and cfg.init:
        _load_init(model, resolve_init(cfg.init, cfg.preset))
    if state is not None:
        model.load_state_dict(state["state_dict"])
        opt.load_state_dict(state["optimizer"])
        scaler.load_state_dict(state["scaler"])
        run.step = int(state["step"])
        set_rng_state(state["rng"])
    if world > 1:
        run.net = torch.nn.parallel.DistributedDataParallel(
            model, device_ids=[device.index] if device.type == "cuda" else None)
    return run


def _load_init(model: BVIMamba, path: Path) -> None:
    """Start from the weights in ``path`` (``train.init``); one line if they do not fit the model."""
    from ..models.checkpoint import load_model  # noqa: PLC0415

    init = load_model(path)
    # the offset bound changes no weight's shape: a run may bound the alignment of weights
    # trained without it (how a diverged DCN is reined in), never free a bounded one
    # nor does the gate's floor, an inference knob (train.ship_floor): weights shipped at 0.9 may
    # be fine-tuned at a lower floor that lets the alpha learn below it
    bound = model.config.offset_bound if model.config.offset_bound > 0 else init.config.offset_bound
    if replace(init.config, offset_bound=bound, alpha_floor=model.config.alpha_floor) != model.config:
        raise UserError(path, f"holds a {init.config} model, not the configured {model.config}; "
                              "set train.preset/model to match or drop train.init")
    model.load_state_dict(init.state_dict())
    log.info("starting from %s", path)
    if init.config.offset_bound != model.config.offset_bound:
        log.info("alignment offsets bounded to %g px (the init's: %g)", model.config.offset_bound, init.config.offset_bound)
    if init.config.alpha_floor != model.config.alpha_floor:
        log.info("the gate's floor %g (the init's: %g)", model.config.alpha_floor, init.config.alpha_floor)


def _step(run: _Run, frames, clean, value_range, loss_cfg: dict) -> torch.Tensor:
    """One optimizer step on a batch; the loss (:func:`marinesnow.train.loss.training_loss`)
    averaged over the ranks."""
    x = to_model_range(frames, value_range).to(run.device, non_blocking=True)
    y = to_model_range(clean, value_range).to(run.device, non_blocking=True)
    with torch.autocast(run.device.type, dtype=run.amp_dtype, enabled=run.amp_dtype is not None):
        pred, alpha_logit, restored = run.net(x, return_restored=True)
    loss, _ = training_loss(pred.float(), y, x[:, x.shape[1] // 2], alpha_logit, loss_cfg, restored.float())
    if not torch.isfinite(loss):
        raise FloatingPointError(f"loss became {loss.item()} at step {run.step + 1}")
    run.opt.zero_grad(set_to_none=True)
    run.scaler.scale(loss).backward()
    run.scaler.step(run.opt)
    run.scaler.update()
    run.step += 1
    lv = loss.detach()
    if run.world > 1:
        torch.distributed.all_reduce(lv)
        lv = lv / run.world
    return lv


def _checkpoint(run: _Run, cfg: TrainConfig, out: Path, epoch: int, fingerprint: str, log_rows: Path) -> None:
    ckdir = out / "checkpoints"
    save_checkpoint(checkpoint_path(ckdir, run.step), {
        **model_state(run.model), "optimizer": run.opt.state_dict(), "scaler": run.scaler.state_dict(),
        "step": run.step, "epoch": epoch, "rng": rng_state(), "train_config": cfg.to_dict(),
        "fingerprint": fingerprint})
    prune_checkpoints(ckdir, cfg.keep_checkpoints)
    copy_atomic(log_rows, ckdir / "log.csv")  # the log so far (still under its temporary name)


def _epoch_batches(cfg: TrainConfig, n: int, per_epoch: int, epoch: int, first: int, rank: int, world: int):
    """This rank's batches of ``epoch`` from batch ``first`` on (a permutation seeded by the epoch)."""
    order = epoch_order(n, cfg.seed, epoch)
    gb = cfg.batch_size * world
    return [order[i * gb + rank * cfg.batch_size: i * gb + (rank + 1) * cfg.batch_size].tolist()
            for i in range(first, per_epoch)]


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
    rank, world, device = distributed(cfg)
    if device.type == "cpu":
        keep_freed_memory()  # full-frame validation: 1.5x faster, see models.runtime
    if cfg.threads:
        torch.set_num_threads(int(cfg.threads))
    fingerprint = cfg.fingerprint(data_id)
    state = _resume_state(cfg, ckdir, fingerprint, resume, rank, world)
    run = _start(cfg, state, rank, world, device)
    if state is not None:
        log.info("resuming from step %d (%s)", run.step, checkpoints(ckdir)[-1][1])

    n = len(train_ds)
    per_epoch = n // (cfg.batch_size * world)
    if per_epoch < 1:
        raise UserError("train.batch_size", f"{cfg.batch_size} × {world} GPU(s) is more than the {n} training pairs")
    total = cfg.steps if cfg.steps is not None else cfg.epochs * per_epoch
    csv_log = CsvLog(out / "log.csv", run.step if state is not None else None, ckdir / "log.csv") if rank == 0 else None
    params = count_parameters(run.model)
    if rank == 0:
        log.info("BVI-Mamba %s: %d parameters; %d training pairs, %d per step, %d steps/epoch, %d steps; %s%s",
                 cfg.preset, params, n, cfg.batch_size * world, per_epoch, total, device,
                 f" ({world} processes)" if world > 1 else "")
    bar = tqdm(total=total, initial=run.step, desc="train", unit="step", disable=not progress or rank != 0,
               dynamic_ncols=True, file=sys.stderr)
    last_val: dict = {}
    rates: list[float] = []
    t_start = time.perf_counter()
    run.net.train()
    try:
        while run.step < total:
            epoch, k = divmod(run.step, per_epoch)
            if hasattr(train_ds, "set_epoch"):
                train_ds.set_epoch(epoch)
            loader = torch.utils.data.DataLoader(
                train_ds, batch_sampler=_epoch_batches(cfg, n, per_epoch, epoch, k, rank, world),
                num_workers=cfg.workers, pin_memory=device.type == "cuda",
                generator=torch.Generator().manual_seed(cfg.seed * 7919 + epoch))
            t0 = time.perf_counter()
            for frames, clean in loader:
                lv = _step(run, frames, clean, value_range, cfg.loss)
                t1 = time.perf_counter()
                rate = cfg.batch_size * world / max(t1 - t0, 1e-9)
                t0 = t1
                rates.append(rate)
                row = {"step": run.step, "epoch": epoch, "loss": f"{lv.item():.8g}",
                       "lr": f"{run.opt.param_groups[0]['lr']:.6g}", "samples_per_s": f"{rate:.4g}"}
                if val_ds is not None and ((cfg.val_every and run.step % cfg.val_every == 0) or run.step == total):
                    last_val = _validate(run, cfg, val_ds, value_range, total, lv, row) or last_val
                    t0 = time.perf_counter()  # validation is not training time
                if rank == 0:
                    csv_log.write(row)
                    if cfg.checkpoint_every and (run.step % cfg.checkpoint_every == 0 or run.step == total):
                        _checkpoint(run, cfg, out, epoch, fingerprint, csv_log.tmp)
                bar.update(1)
                bar.set_postfix(loss=f"{lv.item():.4f}", rate=f"{rate:.2f}/s")
                if run.step >= total:
                    break
        if csv_log is not None:
            csv_log.commit()
    finally:
        bar.close()
        if csv_log is not None:
            csv_log.close()
    elapsed = time.perf_counter() - t_start
    last_val = _final_figures(run, cfg, val_ds, value_range, total, state is not None, last_val)
    return _finish(run, cfg, out, per_epoch, n, params, elapsed, rates, last_val)


def _final_figures(run: _Run, cfg: TrainConfig, val_ds, value_range, total: int, resumed: bool,
                   last_val: dict) -> dict:
    """The last validation and the alignment's offsets, for the summary. A run resumed at its last
    step (stopped after its last checkpoint, before model.pt) trained and validated nothing: it
    validates now, as the uninterrupted run did there, so its model.pt and summary.json are the same."""
    _ship_floor(run, cfg)
    if val_ds is None:
        return last_val
    if resumed and not last_val and run.step >= total:
        last_val = _validate(run, cfg, val_ds, value_range, total, None, {})
    if run.rank == 0 and len(val_ds):
        last_val = {**last_val, "alignment_offsets": _alignment(run, val_ds, value_range)}
    return last_val


def _ship_floor(run: _Run, cfg: TrainConfig) -> None:
    """At the last step, the gate floor that ``model.pt`` ships with (``train.ship_floor``): the
    last validation, the summary and ``model.pt`` are all of the model as it ships."""
    if cfg.ship_floor is not None and run.model.config.alpha_floor != cfg.ship_floor:
        log.info("the gate's floor: %g in training, %g as it ships", run.model.config.alpha_floor, cfg.ship_floor)
        run.model.config = replace(run.model.config, alpha_floor=float(cfg.ship_floor))


def _alignment(run: _Run, val_ds, value_range) -> dict:
    """The offsets of the alignment's DCNs on the first test item (:mod:`..models.diagnostics`),
    with a warning where they diverged, as BasicSR warns for EDVR."""
    frames, _ = val_ds[0]
    stats = alignment_offsets(run.model, to_model_range(frames, value_range).unsqueeze(0).to(run.device))
    for name in diverged(stats):
        log.warning("the alignment's %s DCN predicts offsets of %.0f px on average (over %.0f px: it has diverged "
                    "and aligns nothing; %.0f%% of its taps open)", name, stats[name]["mean_abs_offset_px"],
                    DIVERGED_PX, 100 * stats[name]["open_taps"])
    return stats


def _validate(run: _Run, cfg: TrainConfig, val_ds, value_range, total: int, lv, row: dict) -> dict:
    """Validate on rank 0 (into ``row``); every rank waits for it. The last validation is of the
    model as it ships (:func:`_ship_floor`)."""
    if run.step == total:
        _ship_floor(run, cfg)
    result = {}
    if run.rank == 0:
        # intermediate validations may use a subset; the last one uses all of it
        items = None if run.step == total else cfg.val_items
        result = evaluate(run.model, val_ds, value_range, run.device, items, run.amp_dtype)
        row.update({kk: f"{v:.6g}" for kk, v in result.items()})
        log.info("step %d: loss %s; test split PSNR %.2f dB (snowy input %.2f), SSIM %.4f (%.4f)",
                 run.step, "-" if lv is None else f"{lv.item():.4f}", result["val_psnr"], result["input_psnr"],
                 result["val_ssim"], result["input_ssim"])
    if run.world > 1:
        torch.distributed.barrier()
    return result


def _finish(run: _Run, cfg: TrainConfig, out: Path, per_epoch: int, n: int, params: int, elapsed: float,
            rates: list[float], last_val: dict) -> dict:
    """The run's summary; rank 0 writes ``model.pt`` and ``summary.json``."""
    summary = {
        "preset": cfg.preset, "model_config": run.model.config.to_dict(), "parameters": params,
        "steps": run.step, "epochs": run.step / per_epoch, "training_pairs": n, "device": str(run.device),
        "processes": run.world, "train_seconds": elapsed,
        "median_samples_per_s": float(np.median(rates)) if rates else None, **last_val,
    }
    if "val_psnr" in last_val:
        summary["psnr_gain_db"] = last_val["val_psnr"] - last_val["input_psnr"]
    if run.rank == 0:
        save_model(run.model, out / "model.pt",
                   meta={"train_config": cfg.to_dict(), **{k: v for k, v in summary.items() if k != "model_config"}})
        write_json(out / "summary.json", summary)
    if run.world > 1:
        torch.distributed.barrier()
    return summary
