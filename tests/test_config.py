"""The schema is the one source of defaults: every dataclass that carries a config section
defaults to the schema's values, and the CLI and the workflow build the same training recipe
and enhancement method from the same config file."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
from snakemake.utils import validate

from marinesnow import config as msconfig
from marinesnow.enhance.cli import parse_settings
from marinesnow.enhance.registry import kinds, method_settings
from marinesnow.errors import UserError
from marinesnow.masks.patches import AutoSettings
from marinesnow.masks.snow import MaskSettings
from marinesnow.metrics.evaluate import MetricsOptions
from marinesnow.train.config import TrainConfig

REPO = Path(__file__).resolve().parents[1]
CONFIGS = [REPO / "config" / "config.yaml", REPO / "config" / "paper.yaml"]


def test_dataclass_defaults_are_the_schemas():
    assert TrainConfig() == TrainConfig.from_config({})
    assert MaskSettings() == MaskSettings.from_config({})
    assert AutoSettings() == AutoSettings.from_config(msconfig.section("masks")["auto"])
    assert MetricsOptions() == MetricsOptions.from_config({})
    # and the values are the schema's own, not a copy that could drift
    train = msconfig.section("train")
    assert (TrainConfig().epochs, TrainConfig().steps, TrainConfig().lr) == (train["epochs"], train["steps"], train["lr"])
    assert TrainConfig().patch == msconfig.section("dataset")["augment"]["crop"]


def workflow_config(path: Path) -> dict:
    """The config as the workflow sees it: checked, then filled by snakemake's own validate."""
    cfg = msconfig.load_yaml(path)
    msconfig.check_config(cfg, source=str(path))
    validate(cfg, str(msconfig.SCHEMA_PATH))
    return cfg


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_cli_and_workflow_build_the_same_training_recipe(path):
    cfg = workflow_config(path)
    # what the train rule passes (workflow/rules/train.smk) vs what `marinesnow train --config` reads
    rule_doc = {"train": cfg["train"], "dataset": cfg["dataset"], "seed": cfg["seed"]}
    from_rule = TrainConfig.from_config(copy.deepcopy(rule_doc), where="train")
    from_cli = TrainConfig.from_config(msconfig.load_yaml(path), where=str(path))
    assert from_rule == from_cli


def test_cli_train_flags_override_single_keys(tmp_path):
    from marinesnow import cli

    args = cli.build_parser().parse_args(["train", "--dataset", "s.json", "--out", "o", "--config",
                                          str(CONFIGS[0]), "--steps", "7", "--lr", "0.5"])
    assert args.steps == 7
    base = TrainConfig.from_config(msconfig.load_yaml(CONFIGS[0]))
    got = TrainConfig.from_config(msconfig.load_yaml(CONFIGS[0]), steps=7, lr=0.5)
    assert (got.steps, got.lr) == (7, 0.5)
    assert {k: v for k, v in got.to_dict().items() if k not in ("steps", "lr")} == \
           {k: v for k, v in base.to_dict().items() if k not in ("steps", "lr")}


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: p.name)
def test_cli_and_workflow_build_the_same_methods(path):
    cfg = workflow_config(path)
    for name, spec in cfg["enhance"]["methods"].items():
        from_workflow = method_settings(name, spec)
        kind = from_workflow["kind"]
        flags = [f"{k}={'true' if v is True else 'false' if v is False else v}" for k, v in spec.items()
                 if k not in ("kind", "command")]
        cli_spec = {"kind": kind, **parse_settings(flags)}
        if "command" in spec:
            cli_spec["command"] = spec["command"]
        assert method_settings(name, cli_spec, where="--set") == from_workflow, name


def test_every_kind_has_a_schema_and_defaults():
    assert kinds() == ["none", "median_spatial", "median_adaptive", "median_temporal", "model", "external"]
    model = method_settings("m", {"kind": "model", "checkpoint": "x.pt"})
    assert (model["tile"], model["overlap"], model["batch"], model["border"], model["cache"]) == (448, 192, 1, 8, True)
    assert method_settings("median_temporal", {}) == {"kind": "median_temporal", "k": 3, "frames": 3}


@pytest.mark.parametrize("spec,words", [
    ({"kind": "median_spatial", "k": 4}, r"enhance\.methods\.x\.k: 4 is not valid: expected an odd integer"),
    ({"kind": "median_spatial", "k": 1}, r"enhance\.methods\.x\.k: 1 is less than the minimum of 3"),
    ({"kind": "median_spatial", "kk": 5}, r"enhance\.methods\.x: unknown key\(s\) 'kk'"),
    ({"kind": "median_temporal", "frames": 0}, r"enhance\.methods\.x\.frames: 0 is less than the minimum"),
    ({"kind": "model", "checkpoint": "m.pt", "tile": 64, "overlap": 64}, r"enhance\.methods\.x\.overlap: 64 must be smaller"),
    ({"kind": "externall"}, r"enhance\.methods\.x\.kind: unknown method kind 'externall'"),
    ({"kind": "external"}, r"enhance\.methods\.x: 'command' is required"),
])
def test_bad_method_settings_name_the_key(spec, words):
    with pytest.raises(UserError, match=words):
        method_settings("x", spec)


def test_a_bad_section_value_names_the_key():
    with pytest.raises(UserError, match=r"cfg\.yaml: key 'train\.lr': 0 is less than or equal to the minimum"):
        TrainConfig.from_config({"train": {"lr": 0}}, where="cfg.yaml")
    with pytest.raises(UserError, match=r"key 'masks': unknown key\(s\) 'modee'"):
        MaskSettings.from_config({"modee": "signed"})


def test_heavier_snow_is_part_of_a_runs_identity_and_the_default_keeps_old_fingerprints():
    import hashlib
    import json

    base = TrainConfig()
    # the fingerprint as it was computed before dataset.augment.snow existed
    ident = {k: base.to_dict()[k] for k in TrainConfig.IDENTITY if k not in ("snow", "codec")}
    old = hashlib.sha256(json.dumps({"train": ident, "data": "x"}, sort_keys=True).encode()).hexdigest()[:16]
    assert base.fingerprint("x") == old == TrainConfig.from_dict({"snow": {"gain": [1, 1]}}).fingerprint("x")
    heavy = TrainConfig.from_dict({"snow": {"layers": 2}})
    assert heavy.snow == {"gain": [1.0, 1.0], "layers": 2, "floor": 8, "free": 0.0, "overlay": 0.0}
    assert heavy.fingerprint("x") != old
    assert TrainConfig.from_dict({"snow": {"gain": [1, 2]}}).fingerprint("x") not in (old, heavy.fingerprint("x"))
    # heavier snow as it was fingerprinted before the hard negatives (snow.free, snow.overlay) existed
    ident = {k: heavy.to_dict()[k] for k in TrainConfig.IDENTITY if k != "codec"}  # nor the codec
    ident["snow"] = {"gain": [1.0, 1.0], "layers": 2, "floor": 8}
    before = hashlib.sha256(json.dumps({"train": ident, "data": "x"}, sort_keys=True).encode()).hexdigest()[:16]
    assert heavy.fingerprint("x") == before
    hard = [TrainConfig.from_dict({"snow": {"layers": 2, k: 0.25}}).fingerprint("x") for k in ("free", "overlay")]
    assert len({before, *hard}) == 3


def test_the_codec_augmentation_is_part_of_a_runs_identity_only_when_it_is_on():
    base = TrainConfig()
    assert base.codec == {"share": 0.0, "crf": [18, 28], "dilate": 4}
    # off: the fingerprint of runs from before the key, whatever its other settings
    assert TrainConfig.from_dict({"codec": {"crf": [20, 20]}}).fingerprint("x") == base.fingerprint("x")
    on = TrainConfig.from_config({"dataset": {"augment": {"codec": {"share": 0.5}}}})
    assert on.codec == {"share": 0.5, "crf": [18, 28], "dilate": 4}
    other = TrainConfig.from_dict({"codec": {"share": 0.5, "dilate": 2}})
    assert len({base.fingerprint("x"), on.fingerprint("x"), other.fingerprint("x")}) == 3
    with pytest.raises(UserError, match=r"dataset\.augment\.codec"):
        TrainConfig.from_config({"dataset": {"augment": {"codec": {"crf": [18, 60]}}}})
