"""The shipped weights: present, matching their JSON, loadable; a missing or corrupt file is one line."""

import json
import shutil

import pytest

from marinesnow.errors import UserError
from marinesnow.models.checkpoint import load_model
from marinesnow.models.presets import ModelConfig
from marinesnow.models.weights import WEIGHTS_DIR, sha256_of, shipped_weights


def test_shipped_weights_load_and_match_their_json():
    pt = shipped_weights("tiny")
    info = json.loads((WEIGHTS_DIR / "tiny.json").read_text())
    assert info["sha256"] == sha256_of(pt)
    assert {"command", "manifest_sha256", "validation", "out_of_domain", "train_config"} <= set(info)
    model = load_model(pt)
    # (a JSON from before a config key was added lacks it; the key's default is what loads)
    assert model.config.head == "gated" and model.config == ModelConfig.from_dict(info["model_config"])
    # the two-stage recipe's model (config/pretrain-bounded-id3.yaml), which the demo's train.model matches
    assert model.config.snow_cues and model.config.darken_only and info["init"]["sha256"]
    assert model.config.offset_bound == 10.0 and model.config.alpha_floor == 0.9 == info["recipe"]["pretrain"]["alpha_floor"]


def test_missing_and_corrupt_weights_are_one_line_naming_the_file(tmp_path):
    with pytest.raises(UserError, match=r"tiny\.pt: shipped weights .* are missing") as err:
        shipped_weights("tiny", tmp_path)
    assert "\n" not in str(err.value)
    shutil.copy(WEIGHTS_DIR / "tiny.json", tmp_path / "tiny.json")
    (tmp_path / "tiny.pt").write_bytes((WEIGHTS_DIR / "tiny.pt").read_bytes()[:-100])
    with pytest.raises(UserError, match=r"tiny\.pt: is corrupt") as err:
        shipped_weights("tiny", tmp_path)
    assert "\n" not in str(err.value)
