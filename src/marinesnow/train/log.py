"""``log.csv`` of a training run: one row per step, flushed as it comes; cut back to the
checkpoint on resume. Plain CSV (no torch), so the report reads it cheaply."""

from __future__ import annotations

import csv
import os
from pathlib import Path

from ..outputs import atomic_output

LOG_FIELDS = ["step", "epoch", "loss", "lr", "samples_per_s", "val_psnr", "val_ssim", "input_psnr", "input_ssim"]


class CsvLog:
    """``log.csv``: rows appended and flushed as they come; on resume, cut back to the checkpoint."""

    def __init__(self, path: Path, resume_step: int | None, backup: Path | None = None):
        self.path = path
        kept = []
        # the copy beside the checkpoints survives a workflow manager deleting the outputs
        source = path if path.exists() else backup
        if resume_step is not None and source is not None and source.exists():
            with source.open(newline="") as f:
                kept = [r for r in csv.DictReader(f) if int(r["step"]) <= resume_step]
        with atomic_output(path) as tmp, tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, LOG_FIELDS)
            w.writeheader()
            w.writerows(kept)
        self.f = path.open("a", newline="")
        self.w = csv.DictWriter(self.f, LOG_FIELDS)

    def write(self, row: dict) -> None:
        self.w.writerow({k: row.get(k, "") for k in LOG_FIELDS})
        self.f.flush()

    def close(self) -> None:
        self.f.close()


def read_log(path: str | os.PathLike) -> list[dict]:
    """The rows of a ``log.csv``, numbers as floats (empty cells as None)."""
    with Path(path).open(newline="") as f:
        return [{k: (float(v) if v not in ("", None) else None) for k, v in r.items()} for r in csv.DictReader(f)]


