"""Training from the pipeline's dataset: the splits of a ``summary.json``, the workflow's rule."""

from __future__ import annotations

import hashlib
import json
import logging
import os
import subprocess
from pathlib import Path

import yaml

from ..errors import UserError
from ..models.presets import model_config
from .config import TrainConfig
from .ddp import torchrun_command
from .loop import train

log = logging.getLogger("marinesnow.train")


def pair_datasets(summary: str | os.PathLike, cfg: TrainConfig, root: str | os.PathLike | None = None):
    """The train and test splits of the dataset that ``summary.json`` describes, for ``cfg``."""
    from ..dataset.pairs import PairDataset

    frames = model_config(cfg.preset, cfg.model).frames
    train_ds = PairDataset.from_summary(summary, "train", root=root, frames=frames, crop=cfg.patch,
                                        hflip=cfg.hflip, vflip=cfg.vflip, seed=cfg.seed,
                                        colour=cfg.colour, snow=cfg.snow, codec=cfg.codec)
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


def train_rule(summary, out_dir, doc: dict, threads: int | None = None) -> dict:
    """The ``train`` rule: the recipe of the config document ``doc`` (its ``train``, ``dataset``
    and ``seed``, as :meth:`TrainConfig.from_config` reads them, so the CLI given the same
    config trains the same); resumes a compatible checkpoint; torchrun when ``gpus > 1``."""
    cfg = TrainConfig.from_config(doc, where="train", **({"threads": threads} if threads else {}))
    out = Path(out_dir)
    if cfg.gpus <= 1:
        return train_from_summary(summary, out, cfg, resume="auto")
    out.mkdir(parents=True, exist_ok=True)
    cfg_file = out / ".train_config.yaml"
    cfg_file.write_text(yaml.safe_dump({k: doc[k] for k in ("train", "dataset", "seed") if k in doc}))
    argv = ["train", "--dataset", str(summary), "--out", str(out), "--config", str(cfg_file), "--resume-auto", "-q"]
    if threads:
        argv += ["--threads", str(threads)]
    cmd = torchrun_command(cfg.gpus, argv)
    log.info("running %s", " ".join(cmd))
    rc = subprocess.call(cmd)
    if rc != 0:
        raise UserError("train", f"torchrun exited with status {rc} (see the log above)")
    return json.loads((out / "summary.json").read_text())
