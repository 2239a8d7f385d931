"""BVI-Mamba: shapes at any size, the residual wiring, interchangeable scans, the paper preset."""

from __future__ import annotations

import time

import pytest
import torch

from marinesnow.errors import UserError
from marinesnow.models.blocks import DualUpsample, PatchMerging
from marinesnow.models.bvimamba import BVIMamba, build_model, count_parameters
from marinesnow.models.presets import PRESETS, ModelConfig, model_config
from marinesnow.models.ss2d import cross_merge, cross_scan

# the plain gated head (the tiny preset's gate options off): tests that need them set them
MICRO = dict(depths=[1, 1], heads=[1, 1], embed_dim=8, num_feat=8, deformable_groups=2, extract_blocks=0,
             reconstruct_blocks=1, snow_cues=False, darken_only=False, alpha_floor=0.0)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def micro(**kw) -> BVIMamba:
    torch.manual_seed(0)
    return build_model(model_config("tiny", {**MICRO, **kw}))


def test_tiny_takes_odd_sizes_and_returns_the_centre_frame_shape():
    torch.manual_seed(0)
    model = build_model("tiny").eval()
    x = torch.rand(1, 5, 3, 100, 132) * 2 - 1
    with torch.no_grad():
        y = model(x)
    assert y.shape == (1, 3, 100, 132) and torch.isfinite(y).all()


@pytest.mark.parametrize("hw", [(8, 8), (13, 29), (33, 17)])
def test_one_model_runs_at_many_sizes(hw):
    model = micro().eval()
    x = torch.rand(2, 5, 3, *hw) * 2 - 1
    with torch.no_grad():
        assert model(x).shape == (2, 3, *hw)


def test_zero_correction_branches_return_the_centre_frame_exactly():
    # residual wiring, and padding to the multiple then cropping back, are exact
    model = micro()
    x = torch.rand(1, 5, 3, 21, 30) * 2 - 1
    with torch.no_grad():
        model.frontend.conv_last.weight.zero_()
        model.frontend.conv_last.bias.zero_()
        assert torch.equal(model(x), x[:, 2])  # the U-Net's last conv starts at zero
        model.unet.conv_out.weight.normal_()
        assert not torch.equal(model(x), x[:, 2])


def test_scan_back_ends_are_interchangeable_in_the_model():
    model = micro()
    x = torch.rand(1, 5, 3, 16, 24) * 2 - 1
    outs = []
    for backend in ("reference", "chunked"):
        model.set_scan_backend(backend)
        model.zero_grad()
        y = model(x)
        y.square().mean().backward()
        outs.append((y.detach(), [p.grad.clone() for p in model.parameters() if p.grad is not None]))
    (y1, g1), (y2, g2) = outs
    assert torch.allclose(y1, y2, atol=1e-5, rtol=1e-5)
    assert len(g1) == len(g2) and all(torch.allclose(a, b, atol=1e-5, rtol=1e-4) for a, b in zip(g1, g2))


def test_paper_preset_forward_backward_at_128(capsys):
    torch.manual_seed(0)
    model = build_model("paper")
    n = count_parameters(model)
    x = torch.rand(1, 5, 3, 128, 128) * 2 - 1
    t = time.perf_counter()
    y = model(x)
    y.abs().mean().backward()
    dt = time.perf_counter() - t
    assert y.shape == (1, 3, 128, 128)
    grads = [p.grad for p in model.parameters()]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)
    with capsys.disabled():
        print(f"\n  paper preset: {n:,} parameters; one forward+backward at 1×5×3×128×128 on the CPU: {dt:.1f} s")
    assert 7_000_000 < n < 9_000_000


def test_cross_scan_and_merge_are_inverse():
    x = torch.randn(2, 3, 5, 7)
    xs = cross_scan(x)
    assert xs.shape == (2, 4, 3, 35)
    assert torch.equal(xs[:, 1, :, :5], x[:, :, :, 0])  # column-major starts down the first column
    assert torch.allclose(cross_merge(xs, 5, 7), 4 * x.flatten(2))


def test_block_shapes():
    assert PatchMerging(8)(torch.randn(1, 8, 6, 10)).shape == (1, 16, 3, 5)
    assert DualUpsample(16, 8, 2)(torch.randn(1, 16, 3, 5)).shape == (1, 8, 6, 10)
    assert DualUpsample(8, 8, 4)(torch.randn(1, 8, 3, 5)).shape == (1, 8, 12, 20)


def test_presets_are_data_and_bad_ones_fail_clearly():
    for name in PRESETS:
        cfg = model_config(name)
        assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    assert model_config("paper").multiple == 32
    with pytest.raises(UserError, match="unknown model preset"):
        model_config("huge")
    with pytest.raises(UserError, match="heads"):
        model_config("tiny", {"heads": [3, 3, 3, 3]})
    with pytest.raises(ValueError, match="frames"):
        ModelConfig(frames=4)
    with pytest.raises(UserError, match="offset_bound must be >= 0"):
        model_config("tiny", {"offset_bound": -1})
    assert model_config("tiny", {"offset_bound": 10}).offset_bound == 10.0
    with pytest.raises(ValueError, match="takes 5 frames"):
        micro()(torch.zeros(1, 3, 3, 8, 8))


def _reference_frontend(fe, x):
    """The alignment front end as EDVR writes it (convs of concatenations, all frames in one
    batch, fusion of the concatenated frames): the slow obvious peer of the fast paths."""
    import torch.nn.functional as F

    lrelu = lambda t: F.leaky_relu(t, 0.1)  # noqa: E731
    up = lambda t: F.interpolate(t, scale_factor=2, mode="bilinear", align_corners=False)  # noqa: E731
    B, T, C, H, W = x.shape
    p = fe.pyramid
    f1 = p.extract(lrelu(p.conv_first(x.reshape(B * T, C, H, W))))
    f2 = lrelu(p.l2[1](lrelu(p.l2[0](f1))))
    f3 = lrelu(p.l3[1](lrelu(p.l3[0](f2))))
    nbr = [f1, f2, f3]
    ref = [f.reshape(B, T, *f.shape[1:])[:, fe.centre].repeat_interleave(T, 0) for f in nbr]
    pcd, up_off, up_feat = fe.pcd, None, None
    for i in (2, 1, 0):
        off = lrelu(pcd.offset_conv1[i](torch.cat([nbr[i], ref[i]], 1)))
        off = lrelu(pcd.offset_conv2[i](off if i == 2 else torch.cat([off, up_off], 1)))
        if i < 2:
            off = lrelu(pcd.offset_conv3[i](off))
        feat = pcd.dcn[i](nbr[i], off)
        if i < 2:
            feat = pcd.feat_conv[i](torch.cat([feat, up_feat], 1))
        if i > 0:
            feat = lrelu(feat)
            up_off, up_feat = up(off) * 2, up(feat)
    off = lrelu(pcd.cas_offset_conv2(lrelu(pcd.cas_offset_conv1(torch.cat([feat, ref[0]], 1)))))
    aligned = lrelu(pcd.cas_dcn(feat, off)).reshape(B, -1, H, W)
    return fe.conv_last(fe.reconstruction(fe.fusion(aligned))) + x[:, fe.centre]


def _deforming(model):
    # non-zero offset predictors and U-Net output, so every branch matters
    with torch.no_grad():
        for m in model.modules():
            if hasattr(m, "conv_offset"):
                m.conv_offset.weight.normal_(0, 0.1)
                m.conv_offset.bias.normal_(0, 1.0)
        model.unet.conv_out.weight.normal_(0, 0.1)
    return model


def test_front_end_equals_the_reference_formulation():
    model = _deforming(micro(extract_blocks=1, deformable_groups=4))
    x = torch.rand(2, 5, 3, 20, 28) * 2 - 1
    with torch.no_grad():
        want = _reference_frontend(model.frontend, x)
        got = model.frontend(x)
    assert torch.allclose(got, want, atol=1e-5, rtol=1e-5)
    # and with autograd (training): same values, gradients flow to every parameter
    y = model.frontend(x)
    assert torch.allclose(y, want, atol=1e-5, rtol=1e-5)
    y.square().mean().backward()
    assert all(p.grad is not None for p in model.frontend.parameters())


@pytest.mark.parametrize("cues", [False, True])
def test_forward_from_per_frame_features_equals_forward(cues):
    model = _deforming(micro(snow_cues=cues)).eval()
    x = torch.rand(2, 5, 3, 13, 29) * 2 - 1
    with torch.no_grad():
        if cues:
            model.alpha_head[-1].bias.zero_()
        feats = [model.frame_features(x[:, t]) for t in range(5)]
        window = x if cues else None
        assert torch.allclose(model.forward_features(feats, x[:, 2], window), model(x), atol=1e-6, rtol=1e-6)
        if cues:
            with pytest.raises(ValueError, match="window"):
                model.forward_features(feats, x[:, 2])


def test_the_snow_cues_reach_the_alpha():
    m = micro(snow_cues=True).eval()
    assert m.alpha_head[0].in_channels == m.config.embed_dim + 6 + 2
    x = torch.rand(1, 5, 3, 16, 16) * 2 - 1
    flake = x.clone()
    flake[:, 2, :, 6:9, 6:9] = 1.0  # a bright flake in the centre frame only
    with torch.no_grad():
        m.alpha_head[0].weight.zero_()
        m.alpha_head[0].weight[:, -2:] = 1.0  # the head sees the cues alone
        m.alpha_head[0].bias.zero_()
        _, a0 = m(x, return_alpha=True)
        _, a1 = m(flake, return_alpha=True)
    assert (a1 - a0)[0, 0, 6:9, 6:9].abs().min() > 0
    with pytest.raises(UserError, match="gated"):
        model_config("tiny", {"head": "image", "snow_cues": True}, where="x")


def test_darken_only_gate_never_brightens_and_otherwise_equals_the_gated_head():
    base, dark = _deforming(micro()).eval(), micro(darken_only=True).eval()
    x = torch.rand(2, 5, 3, 13, 29) * 2 - 1
    with torch.no_grad():
        base.alpha_head[-1].bias.fill_(2.0)  # an open gate
        base.unet.conv_out.weight.normal_(0, 0.3)  # a restoration that brightens and darkens
        dark.load_state_dict(base.state_dict())  # the same weights: only the gate's rule differs
        yb, _, restored = base(x, return_restored=True)
        yd, _, restored_d = dark(x, return_restored=True)
    centre = x[:, 2]
    assert torch.equal(restored, restored_d)
    assert (yd <= centre + 1e-6).all()
    darker = restored < centre
    assert darker.any() and (~darker).any()
    assert torch.allclose(yd[darker], yb[darker], atol=1e-6) and torch.allclose(yd[~darker], centre[~darker], atol=1e-6)
    with pytest.raises(UserError, match="gated"):
        model_config("tiny", {"head": "image", "darken_only": True}, where="x")


def test_alpha_floor_passes_the_input_through_where_the_gate_is_unsure():
    base = _deforming(micro()).eval()
    floored = micro(alpha_floor=0.5).eval()
    x = torch.rand(2, 5, 3, 13, 29) * 2 - 1
    with torch.no_grad():
        base.alpha_head[-1].bias.zero_()
        base.alpha_head[-1].weight.normal_(0, 0.5)  # a gate that is unsure in places and sure in others
        floored.load_state_dict(base.state_dict())
        yb, logit, restored = base(x, return_restored=True)
        yf, logit_f, _ = floored(x, return_restored=True)
    g = torch.sigmoid(logit)
    centre = x[:, 2]
    assert torch.equal(logit, logit_f)  # the loss sees the raw alpha
    low, high = (g <= 0.5).expand_as(centre), (g > 0.5).expand_as(centre)
    assert low.any() and high.any()
    assert torch.equal(yf[low], centre[low])
    want = centre + ((g - 0.5) / 0.5) * (restored - centre)
    assert torch.allclose(yf[high], want[high], atol=1e-6)
    with pytest.raises(UserError, match="alpha_floor"):
        model_config("tiny", {"alpha_floor": 1.0}, where="x")
