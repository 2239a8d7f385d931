"""train.loss: the paper's L1 and the harmless loss; the gated head; colour augmentation."""

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from marinesnow.dataset.compose import add_snow
from marinesnow.dataset.pairs import _recolour, colour_lut
from marinesnow.models.bvimamba import build_model
from marinesnow.models.presets import model_config
from marinesnow.train.config import TrainConfig
from marinesnow.train.loss import snow_region, training_loss


def _pair(seed=0):
    g = torch.Generator().manual_seed(seed)
    clean = torch.rand(2, 3, 24, 24, generator=g) * 1.6 - 0.8
    centre = clean.clone()
    centre[:, :, 5:9, 5:9] += 0.5  # one flake
    return clean, centre


def test_l1_is_the_papers_loss():
    clean, centre = _pair()
    cfg = {**TrainConfig().loss, "kind": "l1"}
    loss, parts = training_loss(centre, clean, centre, None, cfg)
    assert loss.item() == pytest.approx(F.l1_loss(centre, clean).item())
    assert set(parts) == {"l1"}


def test_snow_region_is_where_the_layer_is():
    clean, centre = _pair()
    m = snow_region(centre, clean, threshold=10, dilate=1)
    assert m[:, :, 5:9, 5:9].eq(1).all() and m[:, :, 4:10, 4:10].sum() == 2 * 36
    assert m.sum() == 2 * 36


def test_harmless_penalises_a_change_off_the_snow_not_on_it():
    clean, centre = _pair()
    cfg = TrainConfig().loss
    restored = clean.clone()  # removes the flake exactly: identity term 0
    _, parts = training_loss(restored, clean, centre, None, cfg)
    assert parts["identity"] == pytest.approx(0.0, abs=1e-7)
    tinted = restored + torch.tensor([0.0, 0.0, 0.05]).view(1, 3, 1, 1)  # a colour cast everywhere
    loss_t, parts_t = training_loss(tinted, clean, centre, None, cfg)
    assert parts_t["identity"] == pytest.approx(0.05 / 3, rel=1e-4)
    assert loss_t > training_loss(restored, clean, centre, None, cfg)[0]


def test_gated_head_starts_near_identity_and_old_configs_keep_the_image_head():
    torch.manual_seed(0)
    m = build_model("tiny").eval()
    assert m.config.head == "gated"
    x = torch.rand(1, 5, 3, 40, 56) * 2 - 1
    with torch.no_grad():
        out, logit = m(x, return_alpha=True)
    assert logit.shape == (1, 1, 40, 56)
    assert (out - x[:, 2]).abs().max() < 0.05  # alpha ≈ σ(-4): the input passes nearly untouched
    assert model_config("tiny", {"head": "image"}).snow_cues is False  # {head: image} drops the gate's options
    # model files from before the gate had none of its keys
    old = {k: v for k, v in model_config("tiny").to_dict().items()
           if k not in ("head", "alpha_bias", "snow_cues", "darken_only", "alpha_floor")}
    assert model_config("tiny", {}).__class__.from_dict(old).head == "image"  # model files without the key


def test_colour_augmentation_keeps_the_snow_layer_exact():
    rng = np.random.default_rng(1)
    clean = rng.integers(0, 256, (16, 16, 3), dtype=np.uint8)
    mask = rng.integers(-20, 120, (16, 16, 3)).astype(np.int16)
    lut = colour_lut(np.random.default_rng(2), TrainConfig().colour)
    recoloured = _recolour(clean, lut)
    assert not np.array_equal(recoloured, clean)
    snowy = add_snow(recoloured, mask)
    assert np.array_equal(snowy, np.clip(recoloured.astype(int) + mask, 0, 255))


def test_the_restore_term_teaches_the_restoration_behind_a_closed_gate():
    """With the gate closed the output is the input whatever the restoration, so only the
    restore term tells the restoration what the clean frame is under the snow."""
    clean, centre = _pair()
    closed = torch.full((2, 1, 24, 24), -30.0)  # σ ≈ 1e-13
    restored = (centre + 0.1).requires_grad_(True)
    cfg = {**TrainConfig().loss, "restore": 0.0}
    loss0, parts0 = training_loss(centre, clean, centre, closed, cfg, restored)
    assert "restore" not in parts0  # the default: the paper-compatible recipe is unchanged
    cfg["restore"] = 1.0
    loss1, parts1 = training_loss(centre, clean, centre, closed, cfg, restored)
    # the term is the mean |restored − clean| over the flake's (dilated) region only
    snow = snow_region(centre, clean, cfg["snow_threshold"], cfg["dilate"])
    want = ((restored - clean).abs() * snow).sum() / (snow.sum() * 3)
    assert parts1["restore"] == pytest.approx(want.item(), rel=1e-6)
    loss1.backward()
    g = restored.grad
    assert g[:, :, 5:9, 5:9].abs().min() > 0 and g[:, :, 15:, 15:].abs().max() == 0
    assert loss1.item() == pytest.approx(loss0.item() + parts1["restore"], rel=1e-6)


def test_the_restore_term_on_the_whole_frame():
    clean, centre = _pair()
    closed = torch.full((2, 1, 24, 24), -30.0)
    restored = (clean + 0.1).requires_grad_(True)  # a colour cast everywhere, off the snow too
    cfg = {**TrainConfig().loss, "restore": 1.0}
    assert cfg["restore_on"] == "snow"  # the default
    _, on_snow = training_loss(centre, clean, centre, closed, cfg, restored)
    loss, on_both = training_loss(centre, clean, centre, closed, {**cfg, "restore_on": "both"}, restored)
    # each region its own mean: 0.1 on the snow plus 0.1 off it
    assert on_snow["restore"] == pytest.approx(0.1, rel=1e-5) and on_both["restore"] == pytest.approx(0.2, rel=1e-5)
    loss.backward()
    assert restored.grad[:, :, 15:, 15:].abs().min() > 0  # the cast off the snow is taught away as well


def test_the_alpha_can_have_its_own_threshold():
    clean, centre = _pair()
    centre[:, :, 15:18, 15:18] += 0.1  # faint haze: 12.75 levels, snow at 10, not at 30
    logit = torch.full((2, 1, 24, 24), 2.0)
    cfg = {**TrainConfig().loss, "alpha": 1.0}
    assert cfg["alpha_threshold"] is None
    _, p10 = training_loss(centre, clean, centre, logit, cfg)
    _, p30 = training_loss(centre, clean, centre, logit, {**cfg, "alpha_threshold": 30})
    for parts, thr in ((p10, 10), (p30, 30)):
        target = snow_region(centre, clean, thr, cfg["dilate"])
        want = F.binary_cross_entropy_with_logits(logit, target)
        assert parts["alpha"] == pytest.approx(want.item(), rel=1e-6)
    assert p10["alpha"] != pytest.approx(p30["alpha"])


def test_the_model_returns_its_restoration_before_the_gate():
    torch.manual_seed(0)
    m = build_model(model_config("tiny", {"darken_only": False, "alpha_floor": 0.0})).eval()
    x = torch.rand(1, 5, 3, 40, 56) * 2 - 1
    with torch.no_grad():
        out, logit, restored = m(x, return_restored=True)
        assert torch.equal(out, m(x))
    assert restored.shape == out.shape and (restored - out).abs().max() > 0.05
    assert torch.allclose(out, x[:, 2] + torch.sigmoid(logit) * (restored - x[:, 2]), atol=1e-6)
