"""Where a run computes: the device, and DistributedDataParallel under torchrun (one process per
GPU with NCCL, or several CPU processes with gloo: the same code path, tested without a GPU)."""

from __future__ import annotations

import os
import sys

import torch

from ..errors import UserError
from .config import TrainConfig


def resolve_device(cfg: TrainConfig, local_rank: int) -> torch.device:
    if cfg.device == "auto":
        return torch.device(f"cuda:{local_rank}") if torch.cuda.is_available() else torch.device("cpu")
    dev = torch.device(cfg.device)
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise UserError("train.device", f"{cfg.device!r} asked for, but CUDA is not available here")
        dev = torch.device(f"cuda:{local_rank}")
    return dev


def distributed(cfg: TrainConfig) -> tuple[int, int, torch.device]:
    """``(rank, world_size, device)``; under torchrun, starts the process group.

    One process per GPU (``cuda:LOCAL_RANK``, NCCL), or, with ``device: cpu``, several CPU
    processes (gloo): the same DDP code path, which is how the tests check it without a GPU.
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0")) if world > 1 else 0
    device = resolve_device(cfg, local_rank)
    if world <= 1:
        return 0, 1, device
    import torch.distributed as dist

    if device.type == "cuda":
        torch.cuda.set_device(device)
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
    return dist.get_rank(), world, device



def torchrun_command(gpus: int, argv: list[str]) -> list[str]:
    """The command that runs ``marinesnow <argv>`` once per GPU under torchrun."""
    return [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc_per_node={gpus}",
            "-m", "marinesnow.cli", *argv]


