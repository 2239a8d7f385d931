"""Pre-training the shipped weights: many scenes and waters, not the demo's one.

The recipe (``config/pretrain.yaml``) names clean sources — frame stores of rendered scenes and
real SUBVO frames (read in place, never copied) — and snow mask stores; sequences are planned
over all of them exactly as the dataset stage plans (:func:`plan_sequence`) and composed on the
fly with the colour augmentation of ``dataset.augment.colour``. Validation is the out-of-domain
set (:mod:`marinesnow.metrics.ood`): held-out SUBVO frames and a held-out render in other
palettes. ``--ship`` writes ``resources/weights/<preset>.pt`` and its JSON.

    PYTHONPATH=src python -m marinesnow.train.pretrain --config config/pretrain.yaml --out results/pretrain --ship
"""

from __future__ import annotations

import argparse
import copy
import csv
import dataclasses
import hashlib
import json
import shutil
import sys
from pathlib import Path

import numpy as np
import torch
import yaml

from ..dataset.compose import ClipMeta, plan_sequence
from ..dataset.manifest import manifest_tables
from ..dataset.pairs import PairDataset
from ..dataset.store import load_image_folder, open_store
from ..errors import UserError
from ..metrics.ood import (
    PALETTES,
    model_enhancer,
    ood_items,
    repalette,
    score_change,
    score_items,
    snow_free_items,
    summarize,
    summarize_change,
)
from ..metrics.ood_bars import bar_scores
from ..models.bvimamba import build_model
from ..models.checkpoint import average_models, checkpoints, load_model, model_meta, save_model
from ..models.presets import model_config
from ..models.weights import WEIGHTS_DIR, sha256_of, shipped_weights
from ..outputs import write_json
from .config import TrainConfig
from .log import validation_log
from .loop import train


def _sources(spec: list[dict], root: Path) -> dict[str, np.ndarray]:
    """``{name: (N, H, W, 3) uint8}`` of a recipe's source list (``store`` or ``images`` entries)."""
    out = {}
    for s in spec:
        if "store" in s:
            arr = open_store(root / s["store"], np.uint8)
            a, b = s.get("frames", [0, arr.shape[0]])
            arr = arr[a:b]
        else:
            a, b = s.get("frames", [0, 10 ** 9])
            arr = load_image_folder(root / s["images"], a, b, tuple(s.get("size", [640, 360])))
        if "palette" in s:
            arr = repalette(np.asarray(arr), PALETTES[s["palette"]])
        out[s["name"]] = arr
    return out


def pretrain_data(doc: dict, root: Path, frames: int):
    """The training Dataset, the validation items and the manifest hash of a recipe."""
    p = doc["pretrain"]
    clean = _sources(p["train_sources"], root)
    mask_arrays = [open_store(root / m, np.int16) for m in p["masks"]]
    masks = {f"m{a}/p{k}": arr[k] for a, arr in enumerate(mask_arrays) for k in range(arr.shape[0])}
    rng = np.random.default_rng(int(p.get("seed", 0)))
    cm = [ClipMeta(n, a.shape[0], a.shape[2], a.shape[1]) for n, a in clean.items()]
    mm = [ClipMeta(n, a.shape[0], a.shape[2], a.shape[1]) for n, a in masks.items()]
    plans = [("train", plan_sequence(rng, cm, mm, int(p["length"]), "pingpong")) for _ in range(int(p["sequences"]))]
    pairs, seqs = manifest_tables(plans)
    manifest_hash = hashlib.sha256(json.dumps([[s, repr(q)] for s, q in plans]).encode()).hexdigest()
    val = ood_items(_sources(p["val_sources"], root), _val_masks(p, root, mask_arrays), per_source=int(p["val_per_source"]),
                    frames=frames, seed=int(p.get("seed", 0)) + 1)
    return (pairs, seqs, clean, masks), val, manifest_hash


def _val_masks(p: dict, root: Path, mask_arrays=None, strength: float = 1.0) -> np.ndarray:
    masks = open_store(root / p["val_masks"], np.int16) if p.get("val_masks") else \
        (mask_arrays[0] if mask_arrays is not None else open_store(root / p["masks"][0], np.int16))
    masks = np.asarray(masks)
    return masks if strength == 1.0 else np.rint(masks * strength).astype(np.int16)


#: the validation items' snow attenuated to light snow: what gains on full-strength snow can harm
#: light snow (a run at +0.60 dB mean, -0.005 dB worst on the recipe's items was -1.8 dB on one of
#: them at a quarter of the snow), so the recipe's JSON scores both
LIGHT_SNOW = 0.25


def light_snow_items(doc: dict, root: Path, frames: int) -> list:
    """The recipe's validation items with their snow at :data:`LIGHT_SNOW` strength (the same
    windows and the same clean frames)."""
    p = doc["pretrain"]
    return ood_items(_sources(p["val_sources"], root), _val_masks(p, root, strength=LIGHT_SNOW),
                     per_source=int(p["val_per_source"]), frames=frames, seed=int(p.get("seed", 0)) + 1)


def snow_free_val_items(doc: dict, root: Path, frames: int) -> list:
    """The recipe's validation sources as they are, whole frames and no snow added
    (:func:`~marinesnow.metrics.ood.snow_free_items`): whatever a model changes there is harm."""
    p = doc["pretrain"]
    return snow_free_items(_sources(p["val_sources"], root), per_source=int(p["val_per_source"]), frames=frames,
                           seed=int(p.get("seed", 0)) + 2)


class ItemDataset(torch.utils.data.Dataset):
    """OOD items as ``(frames (T, 3, h, w), clean (3, h, w))`` floats in [0, 1] (validation)."""

    def __init__(self, items):
        self.items = items

    def __len__(self):
        return len(self.items)

    def __getitem__(self, i):
        it = self.items[i]
        return (torch.from_numpy(it.snowy).permute(0, 3, 1, 2).float() / 255,
                torch.from_numpy(it.clean).permute(2, 0, 1).float() / 255)


def data_sha256(clean: dict, masks: dict, val: list) -> str:
    """sha256 of the pixels a recipe trains and validates on: every training source, every snow
    mask and every validation item, in order (the recipe names files; this is what was in them)."""
    h = hashlib.sha256()
    for arrays in (clean, masks):
        for name, arr in arrays.items():
            h.update(name.encode())
            h.update(np.ascontiguousarray(arr).data)
    for it in val:
        h.update(np.ascontiguousarray(it.snowy).data)
        h.update(np.ascontiguousarray(it.clean).data)
    return h.hexdigest()


def _datasets(doc: dict, root: Path, cfg: TrainConfig):
    """The training Dataset, the validation items, the manifest hash and the data hash of a recipe."""
    frames = model_config(cfg.preset, cfg.model).frames
    (pairs, seqs, clean, masks), val, manifest_hash = pretrain_data(doc, root, frames)
    train_ds = PairDataset(pairs, seqs, clean, masks, split="train", frames=frames, crop=cfg.patch,
                           hflip=cfg.hflip, vflip=cfg.vflip, seed=cfg.seed, colour=cfg.colour,
                           snow=cfg.snow, codec=cfg.codec)
    return train_ds, val, manifest_hash, data_sha256(clean, masks, val)


def out_of_domain_scores(model, doc: dict, root: Path, val: list) -> dict:
    """The JSON's out-of-domain blocks for ``model`` through the product's enhancer (its frame
    border included): the recipe's validation items, the same with light snow, and snow-free."""
    enhance = model_enhancer(model)
    rows = score_items(enhance, val)
    light = score_items(enhance, light_snow_items(doc, root, model.num_frames))
    free = score_change(enhance, snow_free_val_items(doc, root, model.num_frames))
    # real frames (``images``) are snow-free; a rendered store is a clean clip, which (as the paper's
    # minimal-snow references) carries its recording's light snow: a change there may be a flake
    real = [r for r in free if r["source"] in {s["name"] for s in doc["pretrain"]["val_sources"] if "images" in s}]
    return {"out_of_domain": summarize(rows), "out_of_domain_items": rows,
            "out_of_domain_light_snow": {"strength": LIGHT_SNOW, **summarize(light)},
            "out_of_domain_light_snow_items": light, "snow_free": summarize_change(free), "snow_free_items": free,
            **({"snow_free_real": summarize_change(real)} if real else {})}


def rescore(meta: str | Path, root: str | Path = ".") -> dict:
    """Score shipped weights again (their JSON ``meta``, rewritten in place) with today's enhancer,
    on their recipe's own items and the bars' set (``test_ood``): figures taken before a change to
    the enhancer (the frame border) are not what the product does with them."""
    meta = Path(meta)
    try:
        info = json.loads(meta.read_text())
        info["recipe"]["pretrain"]
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise UserError(meta, f"has no pre-training recipe to score its weights on ({type(err).__name__}: {err})") from None
    model = load_model(shipped_weights(meta.stem, meta.parent))
    _, val, _ = pretrain_data(info["recipe"], Path(root), model.num_frames)
    info.update(out_of_domain_scores(model, info["recipe"], Path(root), val))
    info.update(bar_scores(model, root))  # test_ood
    write_json(meta, info)
    return info


def run(config: str | Path, out: str | Path, ship: bool = False, root: str | Path = ".") -> dict:
    root, out = Path(root), Path(out)
    doc = yaml.safe_load(Path(config).read_text())
    cfg = TrainConfig.from_config(doc, where=str(config))
    floor = _ship_floor(doc, cfg, config)
    train_ds, val, manifest_hash, data_hash = _datasets(doc, root, cfg)
    summary = train(train_ds, ItemDataset(val), out, cfg, value_range=(0.0, 1.0), resume="auto",
                    data_id=manifest_hash)
    averaged = _average(doc, out, cfg, summary["steps"])
    shipped_model = _set_floor(out, floor)
    scores = out_of_domain_scores(shipped_model, doc, root, val)
    command = f"PYTHONPATH=src python -m marinesnow.train.pretrain --config {config} --out {out}" + \
        (" --ship" if ship else "")
    info = {"preset": cfg.preset, "model_config": shipped_model.config.to_dict(), "train_config": cfg.to_dict(),
            "recipe": doc, "manifest_sha256": manifest_hash, "data_sha256": data_hash, "steps": summary["steps"],
            "train_seconds": summary["train_seconds"], "device": summary["device"],
            "validation": {k: summary.get(k) for k in ("val_psnr", "val_ssim", "input_psnr", "input_ssim")},
            **scores, **bar_scores(shipped_model, root), "command": command}
    if (parent := init_provenance(doc)) is not None:
        info["init"] = parent
    if averaged:
        info["averaged_steps"] = averaged
        info["validation"]["averaged_val_psnr"] = float(np.mean([r["output_psnr"] for r in scores["out_of_domain_items"]]))
    info["validation_log"] = validation_log(out / "log.csv")
    last = [r for r in info["validation_log"] if r["step"] == summary["steps"]]
    if info["validation"]["val_psnr"] is None and last:  # resumed at its last step: the log has it
        info["validation"].update(val_psnr=last[-1]["val_psnr"], input_psnr=last[-1]["input_psnr"])
    # the whole run's training time from its log (this call's alone when it resumed a run)
    with open(out / "log.csv", newline="") as fh:
        info["train_seconds_logged"] = sum(cfg.batch_size / float(r["samples_per_s"]) for r in csv.DictReader(fh)
                                           if r.get("samples_per_s"))
    write_json(out / "pretrain.json", info)
    if ship:
        WEIGHTS_DIR.mkdir(parents=True, exist_ok=True)
        dst = WEIGHTS_DIR / f"{cfg.preset}.pt"
        shutil.copyfile(out / "model.pt", dst)
        write_json(WEIGHTS_DIR / f"{cfg.preset}.json", {"file": dst.name, "sha256": sha256_of(dst), **info})
    return info


def _average(doc: dict, out: Path, cfg: TrainConfig, steps: int) -> list[int]:
    """With ``pretrain.average_from: S``, ``model.pt`` becomes the average of the run's
    checkpoints from step ``S`` on (:func:`marinesnow.models.checkpoint.average_models`; the
    last step's own weights are kept as ``model_last.pt``); return the averaged steps."""
    start = doc["pretrain"].get("average_from")
    if start is None:
        return []
    start, every = int(start), int(cfg.checkpoint_every)
    want = [s for s in range(start, steps + 1) if every and s % every == 0] or [steps]
    if want[-1] != steps:
        want.append(steps)
    have = dict(checkpoints(out / "checkpoints"))
    missing = [s for s in want if s not in have]
    if missing:
        raise UserError(out / "checkpoints", f"lacks the checkpoints of steps {missing} that pretrain.average_from "
                                             f"{start} averages: keep them (train.keep_checkpoints >= {len(want)})")
    last = out / "model_last.pt"
    if not last.exists():
        shutil.copyfile(out / "model.pt", last)
    save_model(average_models([have[s] for s in want]), out / "model.pt",
               meta={**model_meta(last), "averaged_steps": want})
    return want


def _ship_floor(doc: dict, cfg: TrainConfig, where) -> float | None:
    """``pretrain.alpha_floor``: the gate floor ``model.pt`` ships with, checked before training.
    An inference knob on the trained weights (no weight changes), for the last stage: training at
    a high floor starves the alpha of gradient below it."""
    floor = doc["pretrain"].get("alpha_floor")
    if floor is not None and not (type(floor) in (int, float) and 0 <= floor < 1
                                  and model_config(cfg.preset, cfg.model).head == "gated"):
        raise UserError(where, f"pretrain.alpha_floor must be in [0, 1) on a gated model, got {floor!r}")
    return floor


def _set_floor(out: Path, floor: float | None) -> torch.nn.Module:
    """``model.pt`` as it ships (eval mode), its gate's floor set to ``floor`` first when given."""
    model = load_model(out / "model.pt")
    if floor is None:
        return model.eval()
    floored = build_model(dataclasses.replace(model.config, alpha_floor=float(floor)))
    floored.load_state_dict(model.state_dict())
    save_model(floored, out / "model.pt", meta={**model_meta(out / "model.pt"), "alpha_floor": float(floor)})
    return floored.eval()


def _check_same_data(meta_path: Path, shipped: dict, data_hash: str, val: list, by_log: bool) -> None:
    """Refuse (one line) to compare a rebuild on other pixels than the shipped weights saw: by
    the data hash where the JSON has one, else by the validation inputs' mean PSNR."""
    if "data_sha256" in shipped:
        if data_hash != shipped["data_sha256"]:
            raise UserError(meta_path, f"was trained on other pixels than the recipe reads today (data sha256 "
                                       f"{shipped['data_sha256'][:12]} vs {data_hash[:12]}): the sources have changed")
        return
    from ..metrics.groundtruth import psnr  # noqa: PLC0415

    now = float(np.mean([psnr(it.snowy[len(it.snowy) // 2], it.clean) for it in val]))
    then = shipped["validation_log"][-1]["input_psnr"] if by_log else \
        float(np.mean([r["input_psnr"] for r in shipped["out_of_domain_items"]]))
    if abs(now - then) > 1e-3:
        raise UserError(meta_path, f"was validated on other inputs than the recipe gives today (mean input PSNR "
                                   f"{then:.2f} vs {now:.2f} dB): the sources have changed since it was trained")


#: what a stage's JSON keeps of the run it started from (``train.init``): enough to rebuild and check it
PARENT_KEYS = ("recipe", "manifest_sha256", "data_sha256", "validation_log", "steps", "command", "init")


def init_provenance(doc: dict) -> dict | None:
    """A recipe that starts from a model file (``train.init``: a path, e.g. stage 1's
    ``model_last.pt``): that file's path and sha256 and, from the ``pretrain.json`` beside it,
    the run that made it (:data:`PARENT_KEYS`, its own ``init`` included), so that ``check``
    can rebuild the whole chain. None for no init or the shipped weights."""
    init = (doc.get("train") or {}).get("init")
    if not init or init == "shipped":
        return None
    path = Path(init)
    parent = {"path": str(init), "sha256": sha256_of(path)}
    beside = path.parent / "pretrain.json"
    if beside.is_file():
        made = json.loads(beside.read_text())
        parent.update({k: made[k] for k in PARENT_KEYS if k in made})
    return parent


def _init_for_check(doc: dict, shipped: dict, meta_path: Path, out: Path, root: Path, tolerance_db: float):
    """Point the rebuild's ``train.init`` at the model it started from: the file itself where it is
    here with the sha256 the JSON recorded, else that run rebuilt (and checked) from its own recipe
    into ``out/init``. Returns that check's result, or None when nothing was rebuilt."""
    parent = shipped.get("init")
    init = doc["train"].get("init")
    if not parent or not init or init == "shipped":
        return None
    path = Path(init)
    if path.is_file() and sha256_of(path) == parent["sha256"]:
        return None
    if "recipe" not in parent:
        raise UserError(meta_path, f"starts from {init}, which is {'other than the file' if path.is_file() else 'not'} "
                                   "here, and keeps no recipe to rebuild it from")
    (out / "init").mkdir(parents=True, exist_ok=True)
    parent_meta = out / "init" / "parent.json"
    write_json(parent_meta, parent)
    res = check(out / "init", None, root, parent_meta, tolerance_db)
    # the rebuild's model.pt is its last step's weights (what a run's model_last.pt keeps); a
    # run's averaged model.pt is made again from the rebuild's checkpoints
    average = (parent["recipe"].get("pretrain") or {}).get("average_from") is not None
    if average and path.name != "model_last.pt":
        _average(parent["recipe"], out / "init", TrainConfig.from_config(parent["recipe"]), res["steps"])
    doc["train"]["init"] = str(out / "init" / "model.pt")
    return res


def check(out: str | Path, steps: int | None = None, root: str | Path = ".", meta: str | Path | None = None,
          tolerance_db: float = 0.3) -> dict:
    """Rebuild the shipped weights from the recipe in their JSON (``meta``, default the tiny
    preset's), to ``steps`` (a validation step of the shipped log; default: all of it), into
    ``out``; compare the validation PSNR at that step with the shipped one. ``ok``: within
    ``tolerance_db``."""
    meta_path = Path(meta) if meta is not None else WEIGHTS_DIR / "tiny.json"
    try:
        shipped = json.loads(meta_path.read_text())
        # weights shipped before the log was kept: their out-of-domain scores after the last step
        by_log = "validation_log" in shipped
        logged = {r["step"]: r["val_psnr"] for r in shipped["validation_log"]} if by_log else \
            {int(shipped["steps"]): float(np.mean([r["output_psnr"] for r in shipped["out_of_domain_items"]]))}
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise UserError(meta_path, f"has no validation log to check against ({err})") from None
    steps = steps or max(logged)
    if steps not in logged:
        raise UserError(meta_path, f"has no validation at step {steps} (validated at {sorted(logged)})")
    doc = copy.deepcopy(shipped["recipe"])
    doc["train"]["steps"] = steps
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rebuilt_init = _init_for_check(doc, shipped, meta_path, out, Path(root), tolerance_db)
    recipe = out / "recipe.yaml"
    recipe.write_text(yaml.safe_dump(doc, sort_keys=False))
    cfg = TrainConfig.from_config(doc, where=str(recipe))
    train_ds, val, manifest_hash, data_hash = _datasets(doc, Path(root), cfg)
    if manifest_hash != shipped["manifest_sha256"]:
        raise UserError(recipe, f"plans other training pairs than the shipped weights' ({manifest_hash[:12]} vs "
                                f"{shipped['manifest_sha256'][:12]}): its sources are not the ones they were trained on")
    _check_same_data(meta_path, shipped, data_hash, val, by_log)
    train(train_ds, ItemDataset(val), out, cfg, value_range=(0.0, 1.0), resume="auto", data_id=manifest_hash)
    if by_log:
        got = {r["step"]: r["val_psnr"] for r in validation_log(out / "log.csv")}[steps]
    else:
        got = float(np.mean([r["output_psnr"] for r in score_items(model_enhancer(load_model(out / "model.pt")), val)]))
    res = {"steps": steps, "shipped_val_psnr": logged[steps], "rebuilt_val_psnr": got,
           "difference_db": got - logged[steps], "tolerance_db": tolerance_db,
           "ok": abs(got - logged[steps]) <= tolerance_db}
    if rebuilt_init is not None:  # the stage it started from, rebuilt too: both must hold
        res["init"] = rebuilt_init
        res["ok"] = res["ok"] and rebuilt_init["ok"]
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m marinesnow.train.pretrain", description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="config/pretrain.yaml")
    ap.add_argument("--out", default="results/pretrain")
    ap.add_argument("--ship", action="store_true", help="write resources/weights/<preset>.pt and .json")
    ap.add_argument("--root", default=".", help="the folder the recipe's paths are relative to")
    ap.add_argument("--check", nargs="?", type=int, const=0, metavar="STEPS",
                    help="rebuild the shipped weights from their JSON's recipe (to STEPS, a validated step; "
                         "default all) into --out and compare the validation PSNR (within 0.3 dB)")
    ap.add_argument("--meta", default=None, help="with --check or --rescore: the weights' JSON (default resources/weights/tiny.json), "
                                                 "e.g. a candidate's kept beside its .pt")
    ap.add_argument("--rescore", action="store_true", help="score --meta's weights again with today's enhancer")
    args = ap.parse_args(argv)
    try:
        if args.rescore:
            info = rescore(args.meta or WEIGHTS_DIR / "tiny.json", args.root)
        elif args.check is not None:
            res = check(args.out, args.check or None, args.root, args.meta)
            print(json.dumps(res, indent=1))
            return 0 if res["ok"] else 1
        else:
            info = run(args.config, args.out, args.ship, args.root)
    except UserError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(json.dumps({"out_of_domain": info["out_of_domain"], "light_snow": info["out_of_domain_light_snow"],
                      "snow_free": info["snow_free"]}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
