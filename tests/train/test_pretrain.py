"""The pre-training recipe on tiny sources: it trains, logs its validations into its JSON, and
``check`` rebuilds the weights from that JSON's recipe and compares the validation PSNR."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from marinesnow.errors import UserError
from marinesnow.train import pretrain


def _sources(root):
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:48, 0:64]
    frames = np.stack([(96 + 60 * np.sin(xx / 5.0 + t / 3) * np.cos(yy / 7.0))[..., None] * [1.0, 0.9, 0.7]
                       for t in range(12)]).clip(0, 255).astype(np.uint8)
    np.save(root / "scene.npy", frames)
    masks = np.zeros((1, 10, 32, 32, 3), np.int16)
    for t in range(10):
        for y, x in rng.integers(2, 30, (6, 2)):
            masks[0, t, y - 1:y + 2, x - 1:x + 2] = 90
    np.save(root / "masks.npy", masks)


RECIPE = {
    "seed": 1,
    "pretrain": {"seed": 3, "sequences": 4, "length": 8,
                 "train_sources": [{"name": "scene", "store": "scene.npy", "frames": [0, 8]}],
                 "masks": ["masks.npy"], "val_per_source": 1,
                 "val_sources": [{"name": "held", "store": "scene.npy", "frames": [8, 12], "palette": "blue_water"}]},
    "train": {"preset": "tiny", "steps": 4, "epochs": None, "batch_size": 1, "lr": 0.001, "val_every": 2,
              "checkpoint_every": 2, "keep_checkpoints": 1, "threads": 1,
              "loss": {"kind": "harmless", "alpha": 1.0, "alpha_pos_weight": 10}},
    "dataset": {"augment": {"crop": 32, "hflip": True, "vflip": False, "colour": {"enabled": True}}},
}


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    root = tmp_path_factory.mktemp("pre")
    _sources(root)
    (root / "recipe.yaml").write_text(yaml.safe_dump(RECIPE))
    info = pretrain.run(root / "recipe.yaml", root / "out", root=root)
    meta = root / "tiny.json"
    meta.write_text(json.dumps(info))
    return root, info, meta


def test_the_recipe_logs_every_validation(trained):
    _, info, _ = trained
    assert [r["step"] for r in info["validation_log"]] == [2, 4]
    assert all(np.isfinite(r["val_psnr"]) for r in info["validation_log"])
    assert info["out_of_domain"]["items"] == 1


def test_check_rebuilds_the_weights_to_a_validated_step(trained, tmp_path):
    root, info, meta = trained
    res = pretrain.check(tmp_path / "re", 2, root=root, meta=meta)
    assert res["ok"] and res["difference_db"] == 0.0  # training is deterministic
    # a shipped figure the recipe does not reproduce fails the check
    wrong = json.loads(meta.read_text())
    wrong["validation_log"][0]["val_psnr"] += 0.5
    meta2 = tmp_path / "wrong.json"
    meta2.write_text(json.dumps(wrong))
    assert not pretrain.check(tmp_path / "re2", 2, root=root, meta=meta2)["ok"]


def test_check_of_weights_shipped_without_a_log_compares_the_out_of_domain_scores(trained, tmp_path):
    root, info, meta = trained
    last_only = {k: v for k, v in json.loads(meta.read_text()).items() if k not in ("validation_log", "data_sha256")}
    (tmp_path / "last.json").write_text(json.dumps(last_only))
    res = pretrain.check(tmp_path / "r", None, root=root, meta=tmp_path / "last.json")
    assert res["steps"] == 4 and res["ok"] and res["difference_db"] == pytest.approx(0.0, abs=1e-9)


def test_rescore_rewrites_stale_out_of_domain_figures_with_todays_enhancer(trained, tmp_path):
    """``--rescore``: shipped weights whose JSON was scored before a change to the enhancer get
    the figures the product's enhancer gives now (here the run's own, so exactly those)."""
    import shutil

    root, info, meta = trained
    shutil.copy(root / "out" / "model.pt", tmp_path / "tiny.pt")
    stale = {**json.loads(meta.read_text()), "sha256": pretrain.sha256_of(tmp_path / "tiny.pt"),
             "out_of_domain": {"mean_psnr_gain_db": 9.0}, "snow_free": {"max_changed": 1.0}, "snow_free_items": []}
    (tmp_path / "tiny.json").write_text(json.dumps(stale))
    pretrain.rescore(tmp_path / "tiny.json", root)
    got = json.loads((tmp_path / "tiny.json").read_text())
    for key in ("out_of_domain", "out_of_domain_items", "out_of_domain_light_snow", "snow_free", "snow_free_items"):
        assert got[key] == json.loads(json.dumps(info[key])), key  # deterministic on the CPU
    assert got["sha256"] == stale["sha256"] and got["recipe"] == info["recipe"]
    assert "snow_free_real" not in got  # no real (image-folder) source in this recipe to judge apart
    (tmp_path / "bare.json").write_text(json.dumps({"sha256": stale["sha256"]}))
    with pytest.raises(UserError, match=r"bare\.json: has no pre-training recipe"):
        pretrain.rescore(tmp_path / "bare.json", root)


def test_snow_free_frames_of_real_sources_are_judged_apart_from_the_renders(trained, tmp_path):
    """A rendered clean clip (a ``store``) is a minimal-snow reference with its recording's light
    snow, so ``snow_free_real`` summarises the real (``images``) sources alone."""
    import cv2

    from marinesnow.models.checkpoint import load_model

    root, info, _ = trained
    (root / "frames").mkdir(exist_ok=True)
    for k, im in enumerate(np.load(root / "scene.npy")):
        cv2.imwrite(str(root / "frames" / f"{k:03d}.png"), im[:, :, ::-1])
    doc = {**info["recipe"], "pretrain": {**info["recipe"]["pretrain"], "val_sources": [
        *info["recipe"]["pretrain"]["val_sources"], {"name": "real", "images": "frames", "size": [64, 48]}]}}
    model = load_model(root / "out" / "model.pt")
    _, val, _ = pretrain.pretrain_data(doc, root, model.num_frames)
    scores = pretrain.out_of_domain_scores(model, doc, root, val)
    real = [r for r in scores["snow_free_items"] if r["source"] == "real"]
    assert real and len(real) < len(scores["snow_free_items"])
    assert scores["snow_free_real"] == pretrain.summarize_change(real)


def test_check_refuses_what_it_cannot_compare(trained, tmp_path):
    root, info, meta = trained
    with pytest.raises(UserError, match="no validation at step 3"):
        pretrain.check(tmp_path / "a", 3, root=root, meta=meta)
    other = json.loads(meta.read_text())
    other["manifest_sha256"] = "0" * 64
    (tmp_path / "other.json").write_text(json.dumps(other))
    with pytest.raises(UserError, match="not the ones they were trained on"):
        pretrain.check(tmp_path / "b", 2, root=root, meta=tmp_path / "other.json")
    last_only = {k: v for k, v in json.loads(meta.read_text()).items() if k != "validation_log"}
    (tmp_path / "last.json").write_text(json.dumps(last_only))  # weights shipped before the log was kept
    with pytest.raises(UserError, match=r"no validation at step 2 \(validated at \[4\]\)"):
        pretrain.check(tmp_path / "d", 2, root=root, meta=tmp_path / "last.json")
    changed = json.loads(meta.read_text())
    changed["data_sha256"] = "f" * 64  # the stores were rebuilt from another render since
    (tmp_path / "changed.json").write_text(json.dumps(changed))
    with pytest.raises(UserError, match="trained on other pixels"):
        pretrain.check(tmp_path / "e", 2, root=root, meta=tmp_path / "changed.json")
    old = {k: v for k, v in json.loads(meta.read_text()).items() if k not in ("validation_log", "data_sha256")}
    old["out_of_domain_items"] = [{**r, "input_psnr": r["input_psnr"] + 1.0} for r in old["out_of_domain_items"]]
    (tmp_path / "old.json").write_text(json.dumps(old))  # weights from before the hash: by the inputs' PSNR
    with pytest.raises(UserError, match="validated on other inputs"):
        pretrain.check(tmp_path / "f", None, root=root, meta=tmp_path / "old.json")
    with pytest.raises(UserError, match="no validation log"):
        pretrain.check(tmp_path / "c", None, root=root, meta=tmp_path / "missing.json")


def test_a_second_stage_keeps_its_init_and_check_rebuilds_the_chain(trained, tmp_path):
    import shutil

    root, info, _ = trained
    stage1 = tmp_path / "stage1"
    shutil.copytree(root / "out", stage1)  # model.pt and the pretrain.json beside it
    doc = {**RECIPE, "train": {**RECIPE["train"], "init": str(stage1 / "model.pt"), "steps": 2, "lr": 0.0005}}
    (tmp_path / "stage2.yaml").write_text(yaml.safe_dump(doc))
    info2 = pretrain.run(tmp_path / "stage2.yaml", tmp_path / "out2", root=root)
    parent = info2["init"]
    assert parent["path"] == str(stage1 / "model.pt") and parent["recipe"] == info["recipe"]
    assert parent["validation_log"] == info["validation_log"] and len(parent["sha256"]) == 64
    meta = tmp_path / "stage2.json"
    meta.write_text(json.dumps(info2))
    # stage 1's weights here as they were: only stage 2 is rebuilt
    res = pretrain.check(tmp_path / "re", None, root=root, meta=meta)
    assert res["ok"] and res["difference_db"] == 0.0 and "init" not in res
    # gone (a fresh clone): stage 1 is rebuilt from its recipe and checked, then stage 2 from it
    (stage1 / "model.pt").unlink()
    res = pretrain.check(tmp_path / "re2", None, root=root, meta=meta)
    assert res["init"]["ok"] and res["init"]["steps"] == 4 and res["ok"] and res["difference_db"] == 0.0
    assert yaml.safe_load((tmp_path / "re2" / "recipe.yaml").read_text())["train"]["init"] == \
        str(tmp_path / "re2" / "init" / "model.pt")
    # a stage 1 that differs from the recorded one, with no recipe to rebuild it: one line naming the JSON
    (stage1 / "model.pt").write_bytes(b"other")
    bare = {**info2, "init": {k: parent[k] for k in ("path", "sha256")}}
    (tmp_path / "bare.json").write_text(json.dumps(bare))
    with pytest.raises(UserError, match=r"bare\.json: starts from .*other than the file here"):
        pretrain.check(tmp_path / "re3", None, root=root, meta=tmp_path / "bare.json")


def test_average_from_makes_the_model_the_mean_of_the_runs_checkpoints(tmp_path):
    import copy

    import torch

    from marinesnow.models.checkpoint import checkpoints, load_model

    _sources(tmp_path)
    recipe = copy.deepcopy(RECIPE)
    recipe["pretrain"]["average_from"] = 2
    recipe["train"].update(steps=6, keep_checkpoints=0)
    (tmp_path / "recipe.yaml").write_text(yaml.safe_dump(recipe))
    info = pretrain.run(tmp_path / "recipe.yaml", tmp_path / "out", root=tmp_path)
    assert info["averaged_steps"] == [2, 4, 6]
    ck = dict(checkpoints(tmp_path / "out" / "checkpoints"))
    states = [load_model(ck[s]).state_dict() for s in (2, 4, 6)]
    got = load_model(tmp_path / "out" / "model.pt").state_dict()
    last = load_model(tmp_path / "out" / "model_last.pt").state_dict()
    moved = 0
    for k, v in got.items():  # the obvious mean, key by key
        if v.is_floating_point():
            want = (states[0][k].double() + states[1][k].double() + states[2][k].double()) / 3
            assert torch.allclose(v.double(), want, atol=1e-6), k
            moved += not torch.equal(states[0][k], states[2][k])
        assert torch.equal(last[k], states[2][k])  # the last step's own weights are kept beside it
    assert moved > 0  # the checkpoints differ, so the mean is not any one of them
    # the scores in the JSON are the average's
    assert info["validation"]["averaged_val_psnr"] == pytest.approx(
        np.mean([r["output_psnr"] for r in info["out_of_domain_items"]]))
    # a run that pruned the checkpoints it would average says so in one line
    recipe["train"].update(keep_checkpoints=1)
    (tmp_path / "recipe2.yaml").write_text(yaml.safe_dump(recipe))
    with pytest.raises(UserError, match="average_from"):
        pretrain.run(tmp_path / "recipe2.yaml", tmp_path / "out2", root=tmp_path)


def test_a_finished_run_runs_again_to_the_same_json(tmp_path):
    """Re-running a finished recipe (e.g. to ship it) trains nothing and reports the log's validation."""
    _sources(tmp_path)
    (tmp_path / "recipe.yaml").write_text(yaml.safe_dump(RECIPE))
    first = pretrain.run(tmp_path / "recipe.yaml", tmp_path / "out", root=tmp_path)
    again = pretrain.run(tmp_path / "recipe.yaml", tmp_path / "out", root=tmp_path)
    assert again["steps"] == first["steps"] == 4 and again["validation_log"] == first["validation_log"]
    assert again["validation"]["val_psnr"] == pytest.approx(first["validation"]["val_psnr"], abs=1e-4)  # the log rounds
    assert again["out_of_domain"] == pytest.approx(first["out_of_domain"])


def test_alpha_floor_ships_the_trained_weights_with_a_higher_gate_floor(tmp_path):
    import copy

    import torch

    from marinesnow.models.checkpoint import checkpoints, load_model

    _sources(tmp_path)
    recipe = copy.deepcopy(RECIPE)
    recipe["pretrain"]["alpha_floor"] = 0.9
    (tmp_path / "recipe.yaml").write_text(yaml.safe_dump(recipe))
    info = pretrain.run(tmp_path / "recipe.yaml", tmp_path / "out", root=tmp_path)
    got = load_model(tmp_path / "out" / "model.pt")
    assert got.config.alpha_floor == 0.9 and info["model_config"]["alpha_floor"] == 0.9
    assert info["train_config"]["model"].get("alpha_floor", 0.0) != 0.9  # trained at its own floor
    last = load_model(dict(checkpoints(tmp_path / "out" / "checkpoints"))[4])
    assert last.config.alpha_floor != 0.9
    assert all(torch.equal(v, last.state_dict()[k]) for k, v in got.state_dict().items())  # no weight moved
    recipe["pretrain"]["alpha_floor"] = 1.5
    (tmp_path / "bad.yaml").write_text(yaml.safe_dump(recipe))
    with pytest.raises(UserError, match=r"bad\.yaml: pretrain\.alpha_floor must be in \[0, 1\)"):
        pretrain.run(tmp_path / "bad.yaml", tmp_path / "bad", root=tmp_path)
    assert not (tmp_path / "bad").exists()  # refused before training


def test_the_json_scores_light_snow_on_the_same_windows(trained):
    _, info, _ = trained
    full, light = info["out_of_domain_items"], info["out_of_domain_light_snow_items"]
    assert info["out_of_domain_light_snow"]["strength"] == pretrain.LIGHT_SNOW
    assert info["out_of_domain_light_snow"]["items"] == len(light) == len(full) > 0
    for f, li in zip(full, light):
        assert (f["source"], f["index"]) == (li["source"], li["index"])
        assert li["input_psnr"] > f["input_psnr"]  # a quarter of the snow: closer to the clean frame
        assert li["snow_fraction"] <= f["snow_fraction"]


def test_the_json_scores_the_change_on_the_snow_free_validation_frames(trained):
    from marinesnow.metrics.ood import model_enhancer, score_change
    from marinesnow.models.checkpoint import load_model

    root, info, _ = trained
    doc = yaml.safe_load((root / "recipe.yaml").read_text())
    items = pretrain.snow_free_val_items(doc, root, 5)
    assert len(items) == len(info["snow_free_items"]) == info["snow_free"]["items"] == 1
    it = items[0]
    assert it.snowy.shape == (5, 48, 64, 3) and not it.snow.any()  # whole frames, no snow
    scene = np.load(root / "scene.npy")
    from marinesnow.metrics.ood import PALETTES, repalette

    held = repalette(scene[8:12], PALETTES["blue_water"])
    assert any(np.array_equal(it.clean, f) for f in held)  # the held-out frames in the source's palette
    # the figures are the written model's on exactly these frames
    again = score_change(model_enhancer(load_model(root / "out" / "model.pt")), items)
    assert again == info["snow_free_items"]
    assert info["snow_free"]["max_changed"] == max(r["changed_off_snow"] for r in again)


def test_rescore_writes_the_bars_own_set_where_the_subvo_frames_are(trained, tmp_path):
    """Beside ``../shared/data/subvo`` (here a stand-in folder of frames), ``--rescore`` also writes
    the ``test_ood`` block the report quotes: the bars' set of ``tests/metrics/test_ood.py``."""
    import shutil

    import cv2

    from marinesnow.metrics import ood, ood_bars

    root, _, meta = trained
    repo, images = tmp_path / "repo", tmp_path / "shared" / "data" / "subvo" / "images"
    repo.mkdir()
    images.mkdir(parents=True)
    for name in ("scene.npy", "masks.npy"):
        shutil.copy(root / name, repo / name)
    rng = np.random.default_rng(2)
    yy, xx = np.mgrid[0:36, 0:64]
    for i in range(ood_bars.BAR_FRAMES[1]):  # a textured, slowly panning scene: windows the model sees as video
        im = (110 + 50 * np.sin((xx + i) / 4.0) * np.cos(yy / 6.0))[..., None] + rng.normal(0, 2, (36, 64, 3))
        cv2.imwrite(str(images / f"{i:05d}.png"), im.clip(0, 255).astype(np.uint8))
    shutil.copy(root / "out" / "model.pt", repo / "tiny.pt")
    info = {**json.loads(meta.read_text()), "sha256": pretrain.sha256_of(repo / "tiny.pt")}
    (repo / "tiny.json").write_text(json.dumps(info))
    block = pretrain.rescore(repo / "tiny.json", repo)["test_ood"]
    assert json.loads((repo / "tiny.json").read_text())["test_ood"] == json.loads(json.dumps(block))
    assert block["snow_free"]["items"] == 2 * (1 + len(ood.PALETTES))
    assert [block[f"strength_{s}"]["items"] for s in ood_bars.BAR_STRENGTHS] == [2 * (1 + len(ood.PALETTES))] * 2
    assert block["snow_free_worst"]["source"].startswith("subvo")
