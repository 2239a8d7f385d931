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


def test_missing_and_corrupt_weights_are_one_line_naming_the_file(tmp_path):
    with pytest.raises(UserError, match=r"tiny\.pt: shipped weights .* are missing") as err:
        shipped_weights("tiny", tmp_path)
    assert "\n" not in str(err.value)
    shutil.copy(WEIGHTS_DIR / "tiny.json", tmp_path / "tiny.json")
    (tmp_path / "tiny.pt").write_bytes((WEIGHTS_DIR / "tiny.pt").read_bytes()[:-100])
    with pytest.raises(UserError, match=r"tiny\.pt: is corrupt") as err:
        shipped_weights("tiny", tmp_path)
    assert "\n" not in str(err.value)


def test_the_kept_candidate_loads_matches_its_json_and_is_not_the_shipped_model():
    """resources/candidates/: trained weights that are not shipped (they miss a bar), kept so that
    no session has to retrain them; each must load through the same sha256 check."""
    folder = WEIGHTS_DIR.parent / "candidates"
    pt = shipped_weights("tiny-hardneg", folder)  # the sha256 check against its JSON
    info = json.loads((folder / "tiny-hardneg.json").read_text())
    assert info["status"].startswith("NOT SHIPPED") and info["sha256"] != json.loads(
        (WEIGHTS_DIR / "tiny.json").read_text())["sha256"]
    model = load_model(pt)
    assert model.config == ModelConfig.from_dict(info["model_config"]) and model.config.snow_cues
