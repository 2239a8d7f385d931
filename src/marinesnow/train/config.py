"""The training recipe: the config's ``train:`` section plus the crop and flips of ``dataset.augment``.

Every default comes from the config schema (:func:`marinesnow.config.section`), so
``marinesnow train`` without ``--config``, ``marinesnow train --config FILE`` and the workflow's
``train`` rule build the same :class:`TrainConfig` from the same config.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from dataclasses import dataclass, field

from ..config import defaults_of, section, sub_schema
from ..errors import UserError
from ..models.presets import model_config

_TRAIN = defaults_of(sub_schema("train"))
_AUGMENT = defaults_of(sub_schema("dataset", "augment"))
_LOSS = defaults_of(sub_schema("train", "loss"))
_COLOUR = defaults_of(sub_schema("dataset", "augment", "colour"))
_SNOW = defaults_of(sub_schema("dataset", "augment", "snow"))
_CODEC = defaults_of(sub_schema("dataset", "augment", "codec"))
_SEED = sub_schema("seed")["default"]


@dataclass
class TrainConfig:
    """What one training run computes and how (see the schema for each key).

    ``patch``, ``hflip`` and ``vflip`` are ``dataset.augment``'s ``crop``, ``hflip`` and
    ``vflip`` (and ``colour``, ``snow`` and ``codec`` its ``colour``, ``snow`` and ``codec``); ``val_patch`` is
    ``train.val_patch`` or else ``dataset.test_crop``; ``seed`` is ``train.seed`` or else the
    top-level ``seed``.
    """

    preset: str = _TRAIN["preset"]
    model: dict = field(default_factory=lambda: dict(_TRAIN["model"]))
    init: str | None = _TRAIN["init"]
    ship_floor: float | None = _TRAIN["ship_floor"]
    loss: dict = field(default_factory=lambda: dict(_LOSS))
    colour: dict = field(default_factory=lambda: dict(_COLOUR))
    snow: dict = field(default_factory=lambda: {**_SNOW, "gain": list(_SNOW["gain"])})
    codec: dict = field(default_factory=lambda: {**_CODEC, "crf": list(_CODEC["crf"])})
    steps: int | None = _TRAIN["steps"]
    epochs: int | None = _TRAIN["epochs"]
    batch_size: int = _TRAIN["batch_size"]
    lr: float = _TRAIN["lr"]
    betas: tuple = tuple(_TRAIN["betas"])
    patch: int | None = _AUGMENT["crop"]
    hflip: bool = _AUGMENT["hflip"]
    vflip: bool = _AUGMENT["vflip"]
    val_every: int = _TRAIN["val_every"]
    val_items: int | None = _TRAIN["val_items"]
    val_patch: int | None = _TRAIN["val_patch"]
    checkpoint_every: int = _TRAIN["checkpoint_every"]
    keep_checkpoints: int = _TRAIN["keep_checkpoints"]
    workers: int = _TRAIN["workers"]
    seed: int = _SEED
    device: str = _TRAIN["device"]
    amp: bool = _TRAIN["amp"]
    gpus: int = _TRAIN["gpus"]
    threads: int | None = _TRAIN["threads"]
    scan_backend: str = _TRAIN["scan_backend"]

    #: keys that change what a run computes; a checkpoint resumes only a run with the same ones
    IDENTITY = ("preset", "model", "init", "loss", "colour", "snow", "codec", "batch_size", "lr", "betas", "patch", "hflip", "vflip",
                "seed", "gpus", "amp")

    #: keys of the config's train section that are for the workflow manager, not the loop
    RESOURCE_KEYS = ("mem_mb", "runtime")

    @classmethod
    def from_config(cls, doc: dict | None, where: str = "config", **overrides) -> TrainConfig:
        """The recipe of a config document (its ``train``, ``dataset`` and ``seed``; missing
        keys take the schema's defaults), then ``overrides`` (TrainConfig field names)."""
        doc = doc or {}
        train = section("train", doc.get("train"), where)
        dataset = section("dataset", doc.get("dataset"), where)
        seed = doc.get("seed", _SEED)
        d = {k: v for k, v in train.items() if k not in cls.RESOURCE_KEYS}
        aug = dataset["augment"]
        d.update(patch=aug["crop"], hflip=aug["hflip"], vflip=aug["vflip"], colour=aug["colour"],
                 snow=aug["snow"], codec=aug["codec"],
                 val_patch=train["val_patch"] or dataset["test_crop"],
                 seed=seed if train["seed"] is None else train["seed"])
        d.update(overrides)
        return cls.from_dict(d, where)

    @classmethod
    def from_dict(cls, d: dict | None, where: str = "train") -> TrainConfig:
        """From TrainConfig field names (as :meth:`to_dict` gives them); ``steps`` wins over
        ``epochs`` when both are set, as the schema says."""
        d = {k: v for k, v in (d or {}).items() if k not in cls.RESOURCE_KEYS}
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise UserError(where, f"unknown keys {unknown}")
        if "betas" in d:
            d["betas"] = tuple(d["betas"])
        if "loss" in d:
            d["loss"] = {**_LOSS, **d["loss"]}
        if "colour" in d:
            d["colour"] = {**_COLOUR, **d["colour"]}
        if "snow" in d:
            d["snow"] = {**_SNOW, **d["snow"]}
            d["snow"]["gain"] = [float(g) for g in d["snow"]["gain"]]
        if "codec" in d:
            d["codec"] = {**_CODEC, **d["codec"]}
            d["codec"]["crf"] = [int(c) for c in d["codec"]["crf"]]
        if d.get("steps") is not None:
            d["epochs"] = None
        cfg = cls(**d)
        if (cfg.steps is None) == (cfg.epochs is None):
            raise UserError(where, "give exactly one of 'steps' and 'epochs'")
        mc = model_config(cfg.preset, cfg.model, where=f"{where}.preset/model")  # fails early if bad
        if cfg.ship_floor is not None and not (type(cfg.ship_floor) in (int, float) and 0 <= cfg.ship_floor < 1
                                               and mc.head == "gated"):
            raise UserError(f"{where}.ship_floor", f"must be in [0, 1) on a gated model, got {cfg.ship_floor!r}")
        return cfg

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["betas"] = list(self.betas)
        return d

    def fingerprint(self, data_id: str = "") -> str:
        ident = {k: self.to_dict()[k] for k in self.IDENTITY}
        if ident["snow"] == {**_SNOW, "gain": [float(g) for g in _SNOW["gain"]]}:
            del ident["snow"]  # the default: runs from before the key keep their fingerprint
        elif not any(ident["snow"].get(k) for k in ("free", "overlay")):  # runs from before these keys
            ident["snow"] = {k: v for k, v in ident["snow"].items() if k not in ("free", "overlay")}
        if not ident["codec"]["share"]:
            del ident["codec"]  # no codec: runs from before the key keep their fingerprint
        text = json.dumps({"train": ident, "data": data_id}, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]
