"""The training loop on a small in-memory snow dataset: it learns, resumes exactly, and leaves a
model file that loads without the training config."""

from __future__ import annotations

import csv
import json
import os

import pytest
import torch

from marinesnow.errors import UserError
from marinesnow.models.checkpoint import checkpoints, load_checkpoint, load_model, model_meta
from marinesnow.train.config import TrainConfig
from marinesnow.train.log import LOG_FIELDS, read_log
from marinesnow.train.loop import adam, evaluate, to_model_range, train

# the plain gated head (an alpha floor keeps the gate shut at first, and this overfits in 150 steps)
MICRO = dict(depths=[1, 1], heads=[1, 1], embed_dim=8, num_feat=8, deformable_groups=2, extract_blocks=0,
             reconstruct_blocks=1, snow_cues=False, darken_only=False, alpha_floor=0.0)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


class SnowPairs(torch.utils.data.Dataset):
    """Smooth clean images; 5 noisy copies of each with independent bright specks (snow)."""

    def __init__(self, n: int, size: int = 24, seed: int = 0, as_float: bool = False, centre_only: bool = False):
        g = torch.Generator().manual_seed(seed)
        low = torch.rand(n, 3, size // 6, size // 6, generator=g)
        self.clean = (torch.nn.functional.interpolate(low, size=size, mode="bilinear") * 200 + 20).to(torch.uint8)
        specks = torch.rand(n, 5, 1, size, size, generator=g) < 0.04
        if centre_only:  # clean neighbours: the snow can be undone by a (learned) linear map
            specks[:, [0, 1, 3, 4]] = False
        # independent sensor noise per frame: without it the snowy frames equal the clean one at
        # every pixel but the specks, and the identity is an exact kink of the L1 loss
        noise = torch.randn(n, 5, 3, size, size, generator=g) * 4
        frames = (self.clean.unsqueeze(1).float() + noise).round().clamp(0, 255).to(torch.uint8)
        self.snowy = torch.where(specks, torch.full_like(frames, 250), frames)
        self.as_float, self.epochs = as_float, []

    def set_epoch(self, epoch):
        self.epochs.append(epoch)

    def __len__(self):
        return len(self.clean)

    def __getitem__(self, i):
        if self.as_float:  # [-1, 1], the loop's default float range
            return self.snowy[i].float() / 127.5 - 1, self.clean[i].float() / 127.5 - 1
        return self.snowy[i], self.clean[i]


def config(**kw) -> TrainConfig:
    base = dict(preset="tiny", model=MICRO, steps=6, batch_size=2, lr=1e-3, patch=24, hflip=False, vflip=False, val_every=3,
                checkpoint_every=3, keep_checkpoints=5, threads=1)
    return TrainConfig(**{**base, **kw})


def test_a_few_steps_overfit_one_batch(tmp_path):
    s = train(SnowPairs(1, centre_only=True), None, tmp_path,
              config(steps=150, batch_size=1, lr=3e-3, checkpoint_every=0), progress=False)
    losses = [r["loss"] for r in read_log(tmp_path / "log.csv")]
    assert len(losses) == 150 == s["steps"]
    assert losses[-1] <= 0.5 * losses[0], losses


def test_resume_gives_the_uninterrupted_loss_curve(tmp_path):
    full = tmp_path / "full"
    train(SnowPairs(6), SnowPairs(2, seed=1), full, config(), progress=False)
    part = tmp_path / "part"
    train(SnowPairs(6), SnowPairs(2, seed=1), part, config(steps=4), progress=False)  # stops mid-epoch 1
    assert [s for s, _ in checkpoints(part / "checkpoints")] == [3, 4]
    os.remove(part / "checkpoints" / "step_00000004.pt")  # as if killed after step 4's row, before its checkpoint
    data = SnowPairs(6)
    train(data, SnowPairs(2, seed=1), part, config(), resume=True, progress=False)
    assert data.epochs[0] == 1  # picked up in epoch 1 (3 steps per epoch), at its first batch
    a, b = read_log(full / "log.csv"), read_log(part / "log.csv")
    assert [r["step"] for r in b] == [1, 2, 3, 4, 5, 6]
    assert [r["loss"] for r in a] == [r["loss"] for r in b]
    assert [r["val_psnr"] for r in a] == [r["val_psnr"] for r in b]
    wa, wb = load_model(full / "model.pt").state_dict(), load_model(part / "model.pt").state_dict()
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


def test_a_run_stopped_after_its_last_checkpoint_resumes_to_the_same_outputs(tmp_path):
    """Killed after the last step's checkpoint but before model.pt: the rerun resumes at the last
    step, trains nothing, and still writes the uninterrupted run's weights and final validation."""
    full = tmp_path / "full"
    s_full = train(SnowPairs(4), SnowPairs(2, seed=1), full, config(steps=3), progress=False)
    part = tmp_path / "part"
    train(SnowPairs(4), SnowPairs(2, seed=1), part, config(steps=3), progress=False)
    os.remove(part / "model.pt")
    os.remove(part / "summary.json")
    s_part = train(SnowPairs(4), SnowPairs(2, seed=1), part, config(steps=3), resume=True, progress=False)
    timing = {"train_seconds", "median_samples_per_s"}
    assert {k: v for k, v in s_part.items() if k not in timing} == {k: v for k, v in s_full.items() if k not in timing}
    assert "val_psnr" in s_part and "psnr_gain_db" in s_part
    assert json.loads((part / "summary.json").read_text())["val_psnr"] == s_full["val_psnr"]
    wa, wb = load_model(full / "model.pt").state_dict(), load_model(part / "model.pt").state_dict()
    assert all(torch.equal(wa[k], wb[k]) for k in wa)


def test_model_file_loads_without_the_training_config(tmp_path):
    train(SnowPairs(4, as_float=True), SnowPairs(2, seed=1, as_float=True), tmp_path, config(steps=3), progress=False)
    raw = torch.load(tmp_path / "model.pt", weights_only=True)
    assert set(raw) == {"format", "model_config", "state_dict", "meta"} and "optimizer" not in raw
    model = load_model(tmp_path / "model.pt")
    assert not model.training and model.config.embed_dim == MICRO["embed_dim"]
    x = torch.rand(1, 5, 3, 19, 23) * 2 - 1
    ck = load_checkpoint(checkpoints(tmp_path / "checkpoints")[-1][1])
    assert {"optimizer", "step", "rng", "train_config", "model_config"} <= set(ck) and ck["step"] == 3
    with torch.no_grad():
        assert torch.equal(model(x), load_model(checkpoints(tmp_path / "checkpoints")[-1][1])(x))
    meta = model_meta(tmp_path / "model.pt")
    assert meta["steps"] == 3 and "val_psnr" in meta


def test_log_and_summary_columns(tmp_path):
    s = train(SnowPairs(4), SnowPairs(2, seed=1), tmp_path, config(steps=3, val_every=2), progress=False)
    with open(tmp_path / "log.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == LOG_FIELDS
    assert [bool(r["val_psnr"]) for r in rows] == [False, True, True]  # every 2 steps and at the end
    assert rows[1]["input_psnr"] and float(rows[0]["samples_per_s"]) > 0
    assert s["psnr_gain_db"] == pytest.approx(s["val_psnr"] - s["input_psnr"])
    assert (tmp_path / "summary.json").exists()
    # the alignment's offsets on the first test item, per DCN, as models.diagnostics measures them
    assert list(s["alignment_offsets"]) == ["level 2", "level 1", "level 0", "cascade"]
    assert all(v["mean_abs_offset_px"] >= 0 and 0 <= v["open_taps"] <= 1 for v in s["alignment_offsets"].values())
    assert json.loads((tmp_path / "summary.json").read_text())["alignment_offsets"] == s["alignment_offsets"]


def test_user_errors(tmp_path):
    with pytest.raises(UserError, match="batch_size"):
        train(SnowPairs(1), None, tmp_path, config(batch_size=2), progress=False)
    with pytest.raises(UserError, match="no checkpoint"):
        train(SnowPairs(2), None, tmp_path / "new", config(), resume=True, progress=False)
    with pytest.raises(UserError, match="unknown keys"):
        TrainConfig.from_dict({"stepz": 3})
    with pytest.raises(UserError, match="exactly one"):
        TrainConfig.from_dict({"steps": None, "epochs": None})
    # the schema: epochs counts only where steps is null
    assert (TrainConfig.from_dict({"steps": 3, "epochs": 2}).steps, TrainConfig.from_dict({"steps": 3}).epochs) == (3, None)


def test_the_model_ships_at_its_ship_floor_validated_there(tmp_path):
    """train.ship_floor: trained at floor 0, the last validation, summary and model.pt are of the
    gate at the ship floor, on the very weights the same run without it leaves."""
    val = SnowPairs(2, seed=1)
    # lr 1e-2: after 4 steps the gate's alpha is 0.02-0.14 on the test items, half of it under 0.05
    plain = train(SnowPairs(4), val, tmp_path / "plain", config(steps=4, lr=1e-2), progress=False)
    s = train(SnowPairs(4), val, tmp_path / "ship", config(steps=4, lr=1e-2, ship_floor=0.05), progress=False)
    a, b = load_model(tmp_path / "plain" / "model.pt"), load_model(tmp_path / "ship" / "model.pt")
    assert (a.config.alpha_floor, b.config.alpha_floor, s["model_config"]["alpha_floor"]) == (0.0, 0.05, 0.05)
    wa, wb = a.state_dict(), b.state_dict()
    assert all(torch.equal(wa[k], wb[k]) for k in wa)  # the floor is not a weight: training ran at 0
    assert s["val_psnr"] == evaluate(b, val)["val_psnr"] != plain["val_psnr"]
    # resumed after its last checkpoint, the run ships the same file
    (tmp_path / "ship" / "model.pt").unlink()
    again = train(SnowPairs(4), val, tmp_path / "ship", config(steps=4, lr=1e-2, ship_floor=0.05), resume=True,
                  progress=False)
    assert again["val_psnr"] == s["val_psnr"] and load_model(tmp_path / "ship" / "model.pt").config.alpha_floor == 0.05
    for bad, model in [(1.0, MICRO), ("0.9", MICRO), (0.5, {**MICRO, "head": "image"})]:
        with pytest.raises(UserError, match="ship_floor"):
            TrainConfig.from_dict({**config().to_dict(), "ship_floor": bad, "model": model})


def test_init_may_bound_the_offsets_of_unbounded_weights_or_move_the_floor_and_nothing_else(tmp_path):
    train(SnowPairs(4), None, tmp_path / "a", config(steps=2), progress=False)
    init = tmp_path / "a" / "model.pt"
    bounded = config(steps=1, lr=1e-9, init=str(init), model={**MICRO, "offset_bound": 10.0})
    train(SnowPairs(4), None, tmp_path / "b", bounded, progress=False)
    a, b = load_model(init), load_model(tmp_path / "b" / "model.pt")
    assert b.config.offset_bound == 10.0 and a.config.offset_bound == 0.0
    wa, wb = a.state_dict(), b.state_dict()
    assert max((wa[k] - wb[k]).abs().max().item() for k in wa) < 1e-6  # started from those weights
    # the gate's floor is an inference knob on the same weights: fine-tuned at another one
    train(SnowPairs(4), None, tmp_path / "f", config(steps=1, init=str(tmp_path / "b" / "model.pt"),
                                                     model={**MICRO, "offset_bound": 10.0, "alpha_floor": 0.5}),
          progress=False)
    assert load_model(tmp_path / "f" / "model.pt").config.alpha_floor == 0.5
    for i, model in enumerate([{**MICRO, "num_feat": 16}, MICRO]):  # another shape; the bound dropped
        with pytest.raises(UserError, match="holds a"):
            train(SnowPairs(4), None, tmp_path / f"c{i}", config(steps=1, init=str(tmp_path / "b" / "model.pt")
                                                                  if i else str(init), model=model), progress=False)


def test_auto_resume_ignores_another_runs_checkpoints(tmp_path):
    train(SnowPairs(4), None, tmp_path, config(steps=3), progress=False)
    s = train(SnowPairs(4), None, tmp_path, config(steps=3, lr=5e-4), resume="auto", progress=False)
    assert s["steps"] == 3 and [r["step"] for r in read_log(tmp_path / "log.csv")] == [1, 2, 3]
    with pytest.raises(UserError, match="another config"):
        train(SnowPairs(4), None, tmp_path, config(steps=4), resume=True, progress=False)


def test_fused_adam_makes_the_per_tensor_loops_update():
    # train()'s optimizer (one fused kernel) against PyTorch's default Adam, over steps with
    # changing gradients, on tensors of several shapes: the same parameters to float rounding
    g = torch.Generator().manual_seed(0)
    shapes = [(3,), (8, 5), (4, 2, 3, 3), (1,)]
    ref = [torch.randn(s, generator=g).requires_grad_() for s in shapes]
    fused = [p.detach().clone().requires_grad_() for p in ref]
    start = [p.detach().clone() for p in ref]
    o_ref = torch.optim.Adam(ref, lr=1e-2, betas=(0.8, 0.95))
    o_fused = adam(fused, 1e-2, (0.8, 0.95))
    for _ in range(20):
        grads = [torch.randn(s, generator=g) for s in shapes]
        for ps, opt in ((ref, o_ref), (fused, o_fused)):
            for p, gr in zip(ps, grads):
                p.grad = gr.clone()
            opt.step()
    assert min((a - b).abs().max().item() for a, b in zip(ref, start)) > 5e-3  # every tensor moved
    for a, b in zip(ref, fused):
        torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-6)


def test_value_ranges():
    u8 = torch.tensor([0, 255], dtype=torch.uint8)
    assert to_model_range(u8).tolist() == [-1.0, 1.0]
    assert to_model_range(torch.tensor([0.0, 0.5, 1.0]), (0.0, 1.0)).tolist() == [-1.0, 0.0, 1.0]


def test_cli_registers_train():
    from marinesnow import cli

    args = cli.build_parser().parse_args(["train", "--dataset", "s.json", "--out", "o", "--steps", "5", "--resume"])
    assert args.command == "train" and args.steps == 5 and args.resume and args.func.__module__ == "marinesnow.train.cli"


# One DDP rank: trains with the loop as torchrun starts it (RANK, WORLD_SIZE, LOCAL_RANK, the
# rendezvous in the environment), then leaves its own weights beside the run's files.
DDP_RANK = """
import sys
import torch
import torch.distributed as dist
sys.path.insert(0, {tests!r})
import marinesnow.train.loop as T
from test_train import SnowPairs, config

made = []
class Recorded(T.BVIMamba):
    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        made.append(self)

T.BVIMamba = Recorded
out = sys.argv[1]
T.train(SnowPairs(8), SnowPairs(2, seed=1), out, config(**{cfg!r}), progress=False)
torch.save(made[0].state_dict(), f"{{out}}/rank{{dist.get_rank()}}.pt")
dist.destroy_process_group()
"""


def test_ddp_on_two_cpu_processes_matches_one_process_with_the_global_batch(tmp_path):
    # train.gpus > 1 runs the loop under torchrun with DDP; with device cpu that is gloo, so
    # the same code path runs here: 2 ranks × batch 1 must follow 1 process × batch 2 (the
    # same pairs per step: rank r takes its slice of each global batch), with identical
    # weights on both ranks after every all-reduced step.
    import subprocess
    import sys

    steps = dict(steps=4, val_every=2, checkpoint_every=2, device="cpu")
    script = tmp_path / "rank.py"
    script.write_text(DDP_RANK.format(tests=os.path.dirname(__file__), cfg=dict(batch_size=1, gpus=2, **steps)))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    run = subprocess.run([sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
                          str(script), str(tmp_path / "ddp")], env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    single = train(SnowPairs(8), SnowPairs(2, seed=1), tmp_path / "one", config(batch_size=2, **steps),
                   progress=False)

    w0, w1 = (torch.load(tmp_path / "ddp" / f"rank{r}.pt", weights_only=True) for r in (0, 1))
    assert all(torch.equal(w0[k], w1[k]) for k in w0), "the ranks drifted apart"
    ddp = load_model(tmp_path / "ddp" / "model.pt").state_dict()
    assert all(torch.equal(ddp[k], w0[k]) for k in w0)  # rank 0 wrote the model
    one = load_model(tmp_path / "one" / "model.pt").state_dict()
    worst = max(float((ddp[k] - one[k]).abs().max()) for k in one)
    # summation order only. Adam's first steps move every weight by about lr (1e-3) whatever the
    # size of its gradient, so the reduction order's noise in the small gradients of the zero-
    # initialised offset convs shows: 6e-7 measured on an Intel AVX-512 CPU, 2.3e-5 on an AMD
    # EPYC (MKL's AVX2 path). Training on other pairs moves them by 7.7e-3.
    assert worst <= 1e-4, worst
    a, b = read_log(tmp_path / "ddp" / "log.csv"), read_log(tmp_path / "one" / "log.csv")
    assert [r["step"] for r in a] == [r["step"] for r in b] == [1, 2, 3, 4]
    assert [r["loss"] for r in a] == pytest.approx([r["loss"] for r in b], rel=1e-5)
    assert [r["val_psnr"] for r in a] == pytest.approx([r["val_psnr"] for r in b], abs=1e-3)
    assert [s for s, _ in checkpoints(tmp_path / "ddp" / "checkpoints")] == [2, 4]
    assert model_meta(tmp_path / "ddp" / "model.pt")["processes"] == 2 and single["processes"] == 1
