"""The shipped pre-trained weights: ``resources/weights/<preset>.pt`` plus ``<preset>.json``
(sha256 of the ``.pt``, the recipe's config, the dataset's manifest hash, the validation and
out-of-domain figures, the command that rebuilt it). ``train.init: shipped`` fine-tunes from
them; ``marinesnow enhance --method model`` without ``--checkpoint`` runs them."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from ..errors import UserError

#: the repository's root (src/marinesnow/models/weights.py → four levels up)
ROOT = Path(__file__).resolve().parents[3]
WEIGHTS_DIR = ROOT / "resources" / "weights"
DEFAULT_PRESET = "tiny"


def shipped_weights(preset: str = DEFAULT_PRESET, folder: str | os.PathLike | None = None) -> Path:
    """The shipped model file of ``preset``, checked against its JSON's sha256; one
    :class:`UserError` line naming the file when it is missing or corrupt."""
    folder = Path(folder) if folder is not None else WEIGHTS_DIR
    pt, meta = folder / f"{preset}.pt", folder / f"{preset}.json"
    if not pt.is_file():
        raise UserError(pt, f"shipped weights of preset {preset!r} are missing; restore them "
                            "(git checkout resources/weights) or rebuild them with config/pretrain.yaml")
    if meta.is_file():
        try:
            want = json.loads(meta.read_text())["sha256"]
        except (ValueError, KeyError) as err:
            raise UserError(meta, f"is not a weights description ({type(err).__name__})") from None
        if sha256_of(pt) != want:
            raise UserError(pt, f"is corrupt: its sha256 differs from {meta.name}'s; restore it "
                                "(git checkout resources/weights) or rebuild it")
    return pt


def resolve_init(init: str | None, preset: str) -> Path | None:
    """``train.init``: None, ``shipped`` (the preset's shipped weights) or a model file path."""
    if not init:
        return None
    return shipped_weights(preset) if init == "shipped" else Path(init)


def sha256_of(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
