"""The alignment diagnostic: the offsets each DCN of the PCD alignment predicts."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.ndimage import gaussian_filter

from marinesnow.models.bvimamba import build_model
from marinesnow.models.diagnostics import DIVERGED_PX, alignment_offsets, diverged
from marinesnow.models.presets import PRESETS
from marinesnow.models.weights import shipped_weights


def _set_offsets(dcn, offset: float, mask_logit: float) -> None:
    """A DCN whose offset conv ignores its input: every Δ is ``offset``, every mask logit ``mask_logit``."""
    n = dcn.groups * dcn.weight.shape[2] * dcn.weight.shape[3]
    with torch.no_grad():
        dcn.conv_offset.weight.zero_()
        dcn.conv_offset.bias[:2 * n] = offset
        dcn.conv_offset.bias[2 * n:] = mask_logit


def _tiny() -> dict:
    return dict(PRESETS["tiny"])


def static_window(h=48, w=64, seed=0, frames=5) -> torch.Tensor:
    """Identical frames of a smooth random texture in the model's range: nothing to align."""
    img = gaussian_filter(np.random.default_rng(seed).random((3, h, w)), sigma=(0, 2, 2))
    img = (img - img.min()) / (img.max() - img.min()) * 2 - 1
    return torch.from_numpy(img).float().expand(1, frames, 3, h, w).contiguous()


def test_offsets_are_read_per_level_from_each_dcn():
    torch.manual_seed(0)
    model = build_model("tiny")
    pcd = model.frontend.pcd
    _set_offsets(pcd.dcn[0], -3.0, 10.0)      # full resolution: |Δ| 3 px, masks open
    _set_offsets(pcd.dcn[1], 0.5, -10.0)      # masks shut (sigmoid(-10) < 0.01)
    _set_offsets(pcd.dcn[2], 0.0, 0.0)
    _set_offsets(pcd.cas_dcn, 2 * DIVERGED_PX, 10.0)
    model.train()
    stats = alignment_offsets(model, static_window())
    assert list(stats) == ["level 2", "level 1", "level 0", "cascade"]
    assert stats["level 0"]["mean_abs_offset_px"] == pytest.approx(3.0)
    assert stats["level 0"]["open_taps"] == 1.0 and stats["level 1"]["open_taps"] == 0.0
    assert stats["level 1"]["mean_abs_offset_px"] == pytest.approx(0.5)
    assert stats["level 2"]["mean_abs_offset_px"] == 0.0 and stats["level 2"]["open_taps"] == 1.0  # sigmoid(0) = ½
    assert diverged(stats) == ["cascade"]
    assert model.training  # left as it was, and no hook left behind
    assert all(not m._forward_hooks for m in model.modules())


def test_a_bounded_model_reports_the_offsets_it_samples_with():
    # model {offset_bound: 4}: a conv asking for 100 px samples at 4·tanh(25) = 4 px, and the
    # diagnostic says so (it reads the raw conv output, then bounds it as the layer does)
    torch.manual_seed(0)
    model = build_model({**_tiny(), "offset_bound": 4.0})
    pcd = model.frontend.pcd
    assert all(d.max_offset == 4.0 for d in (*pcd.dcn, pcd.cas_dcn))
    for d in (*pcd.dcn, pcd.cas_dcn):
        _set_offsets(d, 2 * DIVERGED_PX, 10.0)
    stats = alignment_offsets(model, static_window())
    assert all(s["mean_abs_offset_px"] == pytest.approx(4.0) for s in stats.values()) and not diverged(stats)
    assert build_model("tiny").frontend.pcd.cas_dcn.max_offset == 0.0  # the default leaves them free


def test_shipped_weights_align_a_static_scene_with_small_offsets():
    """The weights before config/pretrain-bounded-id3.yaml had diverged here: 20-30 px at full
    resolution on a static scene (63 px on a real SUBVO frame); these read 0.6 px."""
    from marinesnow.models.checkpoint import load_model

    model = load_model(shipped_weights())
    stats = alignment_offsets(model, static_window(96, 160, frames=model.config.frames))
    assert all(s["mean_abs_offset_px"] <= 5.0 for s in stats.values()), stats
