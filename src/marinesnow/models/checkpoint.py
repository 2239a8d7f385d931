"""Model files and training checkpoints, written atomically (temporary name, then rename).

* a **model file** (``model.pt``): ``{"format", "model_config", "state_dict", "meta"}``;
  :func:`load_model` rebuilds the network from it alone, no training config needed;
* a **checkpoint** (``checkpoints/step_00001000.pt``): the model file's content plus the
  optimizer, the AMP scaler, the step, the RNG states and the training config.

Both load with ``torch.load(weights_only=True)``: plain tensors, numbers, strings, lists.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import torch

from ..errors import UserError
from ..outputs import atomic_output
from .bvimamba import BVIMamba
from .presets import ModelConfig

MODEL_FORMAT = "marinesnow.bvimamba/1"
CHECKPOINT_FORMAT = "marinesnow.checkpoint/1"
_STEP_FILE = re.compile(r"^step_(\d+)\.pt$")


def atomic_save(obj, path: str | os.PathLike) -> Path:
    """``torch.save`` to a temporary file beside ``path``, then rename it over ``path``."""
    with atomic_output(path) as tmp:
        torch.save(obj, tmp)
    return Path(path)


def _unwrap(model: torch.nn.Module) -> BVIMamba:
    return model.module if hasattr(model, "module") else model


def model_state(model: torch.nn.Module, meta: dict | None = None) -> dict:
    m = _unwrap(model)
    return {"format": MODEL_FORMAT, "model_config": m.config.to_dict(),
            "state_dict": {k: v.detach().cpu() for k, v in m.state_dict().items()}, "meta": dict(meta or {})}


def save_model(model: torch.nn.Module, path: str | os.PathLike, meta: dict | None = None) -> Path:
    """Write ``model`` (its config and weights, plus ``meta``) to ``path`` atomically."""
    return atomic_save(model_state(model, meta), path)


def _load(path: str | os.PathLike, formats: tuple[str, ...]) -> dict:
    path = Path(path)
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise UserError(path, "does not exist") from None
    except Exception as err:  # truncated, not a torch file, unsafe pickle
        raise UserError(path, f"is not a readable model file ({type(err).__name__}: {_first_line(err)})") from None
    if not isinstance(obj, dict) or obj.get("format") not in formats:
        raise UserError(path, f"is not a marinesnow model file (format {formats[0]!r} expected)")
    return obj


def _first_line(err: BaseException) -> str:
    """torch.load's messages run to several lines of advice: the first says what is wrong."""
    if "weights_only" in str(err) or not str(err).strip():  # torch's advice, not the problem
        return "not a torch file, or truncated"
    return next(line.strip() for line in str(err).splitlines() if line.strip())


def load_model(path: str | os.PathLike, device: str | torch.device = "cpu", scan_backend: str = "auto",
               map_location: str | torch.device | None = None) -> BVIMamba:
    """The model in ``path`` (a model file or a training checkpoint), in eval mode on ``device``
    (``map_location`` is accepted as a synonym)."""
    if map_location is not None:
        device = map_location
    obj = _load(path, (MODEL_FORMAT, CHECKPOINT_FORMAT))
    model = BVIMamba(ModelConfig.from_dict(obj["model_config"]), scan_backend)
    model.load_state_dict(obj["state_dict"])
    return model.to(device).eval()


def model_meta(path: str | os.PathLike) -> dict:
    """The ``meta`` dict of a model file (training summary), without building the model."""
    return dict(_load(path, (MODEL_FORMAT,)).get("meta") or {})


def save_checkpoint(path: str | os.PathLike, state: dict) -> Path:
    return atomic_save({**state, "format": CHECKPOINT_FORMAT}, path)


def load_checkpoint(path: str | os.PathLike) -> dict:
    return _load(path, (CHECKPOINT_FORMAT,))


def checkpoint_path(folder: str | os.PathLike, step: int) -> Path:
    return Path(folder) / f"step_{step:08d}.pt"


def checkpoints(folder: str | os.PathLike) -> list[tuple[int, Path]]:
    """``(step, path)`` of the checkpoints in ``folder``, oldest first."""
    folder = Path(folder)
    if not folder.is_dir():
        return []
    found = [(int(m.group(1)), p) for p in folder.iterdir() if (m := _STEP_FILE.match(p.name))]
    return sorted(found)


def prune_checkpoints(folder: str | os.PathLike, keep: int) -> None:
    """Delete all but the ``keep`` newest checkpoints (``keep <= 0`` keeps all)."""
    if keep > 0:
        for _, p in checkpoints(folder)[:-keep]:
            p.unlink(missing_ok=True)


def average_models(paths: list[str | os.PathLike]) -> BVIMamba:
    """The equal-weight average of the weights in ``paths`` (model files or checkpoints of one
    architecture): stochastic weight averaging over a run's checkpoints (Izmailov et al. 2018,
    ``torch.optim.swa_utils``' rule). Integer buffers are the last file's.

    A run at a high learning rate wanders: the tiny preset's out-of-domain worst item swung
    between +0.00 and −11 dB from one checkpoint 200 steps to the next (config/pretrain.yaml);
    the average of its checkpoints sits in the middle of that wandering and swings far less.
    """
    if not paths:
        raise ValueError("no model files to average")
    models = [load_model(p) for p in paths]
    configs = {m.config for m in models}
    if len(configs) > 1:
        raise UserError(paths[0], f"cannot be averaged with models of other architectures ({len(configs)} configs)")
    avg = models[-1]
    states = [m.state_dict() for m in models]
    merged = {k: (torch.stack([s[k] for s in states]).mean(dim=0) if v.is_floating_point() else v)
              for k, v in states[-1].items()}
    avg.load_state_dict(merged)
    return avg
