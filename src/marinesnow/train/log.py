"""``log.csv`` of a training run: one row per step, flushed as it comes into its temporary name
(``.log.tmpPID.csv``) and renamed to ``log.csv`` when the run completes, so an interrupted run
leaves no partial log at the final path (its rows up to the last checkpoint live on in
``checkpoints/log.csv``); cut back to the checkpoint on resume. Plain CSV (no torch), so the
report reads it cheaply."""

from __future__ import annotations

import csv
import os
from pathlib import Path

from ..outputs import commit, discard, temporary_path

LOG_FIELDS = ["step", "epoch", "loss", "lr", "samples_per_s", "val_psnr", "val_ssim", "input_psnr", "input_ssim"]


class CsvLog:
    """``log.csv``: rows appended and flushed as they come (to :attr:`tmp`); on resume, cut back to
    the checkpoint; :meth:`commit` renames it into place, :meth:`close` without it removes it."""

    def __init__(self, path: Path, resume_step: int | None, backup: Path | None = None):
        self.path = path
        kept = []
        # the copy beside the checkpoints survives a workflow manager deleting the outputs
        source = path if path.exists() else backup
        if resume_step is not None and source is not None and source.exists():
            with source.open(newline="") as f:
                kept = [r for r in csv.DictReader(f) if int(r["step"]) <= resume_step]
        self.tmp = temporary_path(path)
        self.f = self.tmp.open("w", newline="")
        self.w = csv.DictWriter(self.f, LOG_FIELDS)
        self.w.writeheader()
        self.w.writerows(kept)
        self.f.flush()
        self.committed = False

    def write(self, row: dict) -> None:
        self.w.writerow({k: row.get(k, "") for k in LOG_FIELDS})
        self.f.flush()

    def commit(self) -> None:
        """The run is complete: ``log.csv`` in place."""
        self.f.close()
        commit(self.tmp, self.path)
        self.committed = True

    def close(self) -> None:
        self.f.close()
        if not self.committed:
            discard(self.tmp)


def read_log(path: str | os.PathLike) -> list[dict]:
    """The rows of a ``log.csv``, numbers as floats (empty cells as None)."""
    with Path(path).open(newline="") as f:
        return [{k: (float(v) if v not in ("", None) else None) for k, v in r.items()} for r in csv.DictReader(f)]


def validation_log(path: str | Path) -> list[dict]:
    """The validation rows of a training ``log.csv``: ``[{step, val_psnr, input_psnr}]``."""
    with open(path, newline="") as fh:
        return [{"step": int(r["step"]), "val_psnr": float(r["val_psnr"]), "input_psnr": float(r["input_psnr"])}
                for r in csv.DictReader(fh) if r.get("val_psnr")]
