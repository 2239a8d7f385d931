"""Modulated deformable convolution: the pure PyTorch kernel against an obvious per-pixel loop,
its gradients, and (where torchvision imports) torchvision's own kernel; then the compiled CPU
kernel (models/dcn_cpu.cpp via models/native.py) against the same references and the pure
PyTorch kernel's autograd, on every layout and size path it has (SSE channel vectors for 2 and 4
channels per offset group, the generic loop otherwise; AVX2 blocks of eight pixels and the
scalar rest of a row; NCHW, channels-last and strided inputs; one thread and several), and its
build and fallback. Those are skipped where no C++ compiler builds it, except in CI (CI=true),
where that is a failure."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import torch
import torch.nn.functional as F

from marinesnow.models import deform, native
from marinesnow.models.deform import ModulatedDeformConv2d, deform_conv2d_native, deform_conv2d_torch
from marinesnow.models.deform_reference import deform_conv2d_loop, deform_conv2d_simple

try:
    from torchvision.ops import deform_conv2d as tv_deform_conv2d
except Exception:  # absent, or a build that does not match this torch
    tv_deform_conv2d = None


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def rel(a, b):
    a, b = a.detach().double(), b.detach().double()
    return float((a - b).norm() / b.norm().clamp_min(1e-30))


def case(seed, B=2, C=4, H=5, W=6, cout=4, k=(3, 3), groups=1, G=2, stride=1, padding=1, dilation=1,
         spread=2.5, dtype=torch.float32):
    rng = torch.Generator().manual_seed(seed)
    kh, kw = k
    sh, sw = (stride, stride) if isinstance(stride, int) else stride
    ph, pw = (padding, padding) if isinstance(padding, int) else padding
    dh, dw = (dilation, dilation) if isinstance(dilation, int) else dilation
    oh = (H + 2 * ph - dh * (kh - 1) - 1) // sh + 1
    ow = (W + 2 * pw - dw * (kw - 1) - 1) // sw + 1
    x = torch.randn(B, C, H, W, generator=rng, dtype=dtype)
    w = torch.randn(cout, C // groups, kh, kw, generator=rng, dtype=dtype)
    b = torch.randn(cout, generator=rng, dtype=dtype)
    # offsets reach well outside the image, so the zero-padding rule is exercised
    off = torch.randn(B, 2 * G * kh * kw, oh, ow, generator=rng, dtype=dtype) * spread
    mask = torch.rand(B, G * kh * kw, oh, ow, generator=rng, dtype=dtype)
    return x, off, w, b, mask, dict(stride=stride, padding=padding, dilation=dilation)


CASES = [
    dict(),
    dict(G=1, C=3, cout=2),
    dict(groups=2, G=4, cout=6),
    dict(stride=2, H=7, W=7),
    dict(stride=(2, 1), padding=(0, 2), dilation=(1, 2), H=6, W=8),
    dict(k=(1, 3), padding=(0, 1)),
    dict(H=1, W=4, padding=1),
    dict(H=3, W=1, padding=1, spread=0.7),
    dict(spread=6.0, H=4, W=4),
]


@pytest.mark.parametrize("i", range(len(CASES)))
def test_torch_kernel_equals_per_pixel_loop(i):
    x, off, w, b, mask, kw = case(i, **CASES[i])
    for m in (mask, None):
        for bias in (b, None):
            got = deform_conv2d_torch(x, off, w, bias, mask=m, **kw)
            want = deform_conv2d_loop(x, off, w, bias, mask=m, **kw)
            assert got.shape == want.shape
            assert rel(got, want) <= 1e-5


def test_integer_offsets_sample_pixels_exactly():
    # Offsets (0, 1) on every tap of a 1×1 kernel shift the image left by one, zero at the edge.
    x = torch.arange(12.0).view(1, 1, 3, 4)
    w = torch.ones(1, 1, 1, 1)
    off = torch.zeros(1, 2, 3, 4)
    off[:, 1] = 1.0
    got = deform_conv2d_torch(x, off, w)
    want = torch.cat([x[..., 1:], torch.zeros(1, 1, 3, 1)], dim=-1)
    assert torch.equal(got, want)


def test_gradients_match_finite_differences():
    x, off, w, b, mask, kw = case(3, B=1, C=2, H=4, W=5, cout=2, G=1, spread=1.3, dtype=torch.float64)
    args = [t.requires_grad_() for t in (x, off, w, b, mask)]
    assert torch.autograd.gradcheck(lambda x, o, w, b, m: deform_conv2d_torch(x, o, w, b, mask=m, **kw), args,
                                    eps=1e-6, atol=1e-5)


def test_module_starts_as_half_a_plain_convolution():
    m = ModulatedDeformConv2d(8, 6, deformable_groups=4)
    x = torch.randn(1, 8, 9, 7)
    with torch.no_grad():
        got = m(x, torch.randn(1, 8, 9, 7))
        want = F.conv2d(x, m.weight * 0.5, m.bias, padding=1)
    assert rel(got, want) <= 1e-5


@pytest.mark.skipif(tv_deform_conv2d is None, reason="torchvision is not importable beside this torch")
@pytest.mark.parametrize("i", range(len(CASES)))
def test_torch_kernel_equals_torchvision(i):
    x, off, w, b, mask, kw = case(100 + i, **CASES[i])
    args = [t.clone().requires_grad_() for t in (x, off, w, b, mask)]
    mine = deform_conv2d_torch(*args[:4], mask=args[4], **kw)
    targs = [t.clone().requires_grad_() for t in (x, off, w, b, mask)]
    theirs = tv_deform_conv2d(targs[0], targs[1], targs[2], targs[3], mask=targs[4], **kw)
    assert rel(mine, theirs) <= 1e-5
    gy = torch.randn(mine.shape, generator=torch.Generator().manual_seed(i))
    g1 = torch.autograd.grad((mine * gy).sum(), args)
    g2 = torch.autograd.grad((theirs * gy).sum(), targs)
    for a, c in zip(g1, g2):
        assert rel(a, c) <= 1e-4


def test_non_contiguous_inputs():
    # channels-last tensors (what convolutions hand on after a flipped numpy batch)
    x, off, w, b, mask, kw = case(9)
    got = deform_conv2d_torch(x.to(memory_format=torch.channels_last), off.to(memory_format=torch.channels_last),
                              w, b, mask=mask.to(memory_format=torch.channels_last), **kw)
    assert rel(got, deform_conv2d_loop(x, off, w, b, mask=mask, **kw)) <= 1e-5


def test_simple_kernel_equals_fast_kernel_with_and_without_autograd():
    # the in-place no-autograd branch, the autograd branch, and the plain one-grid_sample kernel
    for i in (0, 2, 4):
        x, off, w, b, mask, kw = case(50 + i, **CASES[i])
        with torch.no_grad():
            fast = deform_conv2d_torch(x, off, w, b, mask=mask, **kw)
        args = [t.clone().requires_grad_() for t in (x, off, w, b, mask)]
        grad_path = deform_conv2d_torch(*args[:4], mask=args[4], **kw)
        simple = deform_conv2d_simple(x, off, w, b, mask=mask, **kw)
        assert rel(fast, simple) <= 1e-6 and rel(grad_path, simple) <= 1e-6


def learned_module(cin, cout, groups):
    """A DCN module whose offset conv is no longer zero (offsets of a few pixels, masks not ½)."""
    torch.manual_seed(3)
    m = ModulatedDeformConv2d(cin, cout, deformable_groups=groups)
    with torch.no_grad():
        m.conv_offset.weight.normal_(0, 0.3)
        m.conv_offset.bias.normal_(0, 1.0)
    return m


def test_module_equals_loop_reference_with_learned_offsets():
    m = learned_module(8, 6, 4)
    x, guide = torch.randn(2, 8, 7, 9), torch.randn(2, 8, 7, 9)
    with torch.no_grad():
        o = m.conv_offset(guide)
        want = deform_conv2d_loop(x, o[:, :72], m.weight, m.bias, 1, 1, 1, torch.sigmoid(o[:, 72:]))
        for fmt in (torch.contiguous_format, torch.channels_last):
            got = m(x.contiguous(memory_format=fmt), guide.contiguous(memory_format=fmt))
            assert rel(got, want) <= 1e-5


@pytest.mark.parametrize("bound", [0.5, 3.0])
def test_bounded_module_samples_at_bound_tanh_of_its_offsets(bound):
    # offsets of a few pixels through b·tanh(Δ / b): the inference (native, in place) path, both
    # layouts, and the autograd path all equal the loop at the bounded offsets
    m = learned_module(8, 6, 4)
    m.max_offset = bound
    x, guide = torch.randn(2, 8, 7, 9), torch.randn(2, 8, 7, 9)
    with torch.no_grad():
        o = m.conv_offset(guide)
        assert o[:, :72].abs().max() > 2 * bound  # the bound must bite
        want = deform_conv2d_loop(x, bound * torch.tanh(o[:, :72] / bound), m.weight, m.bias, 1, 1, 1,
                                  torch.sigmoid(o[:, 72:]))
        unbounded = deform_conv2d_loop(x, o[:, :72], m.weight, m.bias, 1, 1, 1, torch.sigmoid(o[:, 72:]))
        assert rel(unbounded, want) > 1e-2
        for fmt in (torch.contiguous_format, torch.channels_last):
            got = m(x.contiguous(memory_format=fmt), guide.contiguous(memory_format=fmt))
            assert rel(got, want) <= 1e-5
    xg = x.clone().requires_grad_()
    got = m(xg, guide)
    assert rel(got.detach(), want) <= 1e-5
    (g,) = torch.autograd.grad(got.sum(), xg)
    assert torch.isfinite(g).all()


# --------------------------------------------------------------------------- the native kernel


@pytest.fixture(scope="module")
def kernel():
    lib = native.library()
    if lib is None:
        why = f"the native deformable kernel did not build: {native.problem()}"
        if os.environ.get("CI"):
            pytest.fail(f"CI must test the native kernel, but {why}")
        pytest.skip(why)
    return lib


# CASES (tiny images: the scalar rest of a row only) plus rows long enough for AVX2 blocks, and
# 1, 2, 3, 4, 8 and 16 channels per offset group
NATIVE_CASES = CASES + [
    dict(B=1, C=8, G=2, H=3, W=21, cout=3),                # 4 per group (SSE), 2 blocks + 5
    dict(B=1, C=16, G=8, H=3, W=17, cout=2, spread=4.0),   # 2 per group (the paper preset)
    dict(B=1, C=8, G=1, H=3, W=16, cout=2),                # 8 per group, whole blocks only
    dict(B=1, C=16, G=1, H=3, W=9, cout=2, stride=2, padding=2, dilation=2),
    dict(B=1, C=6, G=2, H=4, W=11, cout=2),                # 3 per group: the generic loop
]


@pytest.mark.parametrize("i", range(len(NATIVE_CASES)))
def test_native_kernel_equals_per_pixel_loop(kernel, i):
    x, off, w, b, mask, kw = case(200 + i, **NATIVE_CASES[i])
    for m, bias in ((mask, b), (None, None)):  # DCNv2 with a bias, DCNv1 without
        want = deform_conv2d_loop(x, off, w, bias, mask=m, **kw)
        got = deform_conv2d_native(x, off, w, bias, mask=m, **kw)
        assert got.shape == want.shape
        assert rel(got, want) <= 1e-5, m is None
        with torch.no_grad():  # the reused column buffer
            assert rel(deform_conv2d_native(x, off, w, bias, mask=m, **kw), want) <= 1e-5


@pytest.mark.parametrize("i", [0, 2, 3, 6, 9, 10, 13])
def test_native_gradients_match_finite_differences(kernel, i):
    spec = dict(NATIVE_CASES[i])
    spec.update(B=1, H=min(spec.get("H", 5), 4), W=min(spec.get("W", 6), 9), cout=2, spread=min(spec.get("spread", 2.5), 1.6))
    x, off, w, b, mask, kw = case(300 + i, dtype=torch.float64, **spec)
    args = [t.requires_grad_() for t in (x, off, w, b, mask)]
    assert torch.autograd.gradcheck(lambda x, o, w, b, m: deform_conv2d_native(x, o, w, b, mask=m, **kw), args,
                                    eps=1e-6, atol=1e-5)
    assert torch.autograd.gradcheck(lambda x, o, w: deform_conv2d_native(x, o, w, **kw), args[:3], eps=1e-6, atol=1e-5)


@pytest.mark.parametrize("i", range(len(NATIVE_CASES)))
def test_native_float32_gradients_equal_the_torch_kernels(kernel, i):
    # float32 runs the SSE/AVX2 code (float64 the generic one): its gradients against autograd
    # through grid_sample
    x, off, w, b, mask, kw = case(400 + i, **NATIVE_CASES[i])
    a1 = [t.clone().requires_grad_() for t in (x, off, w, b, mask)]
    a2 = [t.clone().requires_grad_() for t in (x, off, w, b, mask)]
    y1 = deform_conv2d_native(*a1[:4], mask=a1[4], **kw)
    y2 = deform_conv2d_torch(*a2[:4], mask=a2[4], **kw)
    gy = torch.randn(y1.shape, generator=torch.Generator().manual_seed(i))
    g1 = torch.autograd.grad((y1 * gy).sum(), a1)
    g2 = torch.autograd.grad((y2 * gy).sum(), a2)
    for name, p, q in zip(("input", "offset", "weight", "bias", "mask"), g1, g2):
        assert rel(p, q) <= 1e-4, name


def test_native_reads_channels_last_and_strided_inputs_and_returns_their_gradients(kernel):
    x, off, w, b, mask, kw = case(7, B=3, C=8, G=2, H=6, W=17)
    want = deform_conv2d_loop(x, off, w, b, mask=mask, **kw)
    wide = torch.randn(3, 12, 6, 17)
    wide[:, 2:10] = x
    views = {
        "channels-last": lambda leaf: leaf.contiguous(memory_format=torch.channels_last),
        "channel slice": lambda leaf: torch.cat([wide[:, :2], leaf, wide[:, 10:]], dim=1)[:, 2:10],
        "batch slice": lambda leaf: torch.stack([leaf, torch.zeros_like(leaf)], dim=1)[:, 0],
        "columns outer": lambda leaf: leaf.transpose(2, 3).contiguous().transpose(2, 3),
    }
    gy = torch.randn(want.shape, generator=torch.Generator().manual_seed(1))
    ref = x.clone().requires_grad_()
    (gref,) = torch.autograd.grad((deform_conv2d_torch(ref, off, w, b, mask=mask, **kw) * gy).sum(), [ref])
    for name, view in views.items():
        leaf = x.clone().requires_grad_()
        inp = view(leaf)
        assert not inp.is_contiguous(), name
        got = deform_conv2d_native(inp, off, w, b, mask=mask, **kw)
        assert rel(got, want) <= 1e-5, name
        (gx,) = torch.autograd.grad((got * gy).sum(), [leaf])
        assert rel(gx, gref) <= 1e-4, name


@pytest.mark.parametrize("B", [1, 3])
def test_native_threads_give_the_same_bits_as_one(kernel, B):
    # rows of taps (forward) and batch items or (item, group) pairs (backward) are split between
    # threads; each element is still summed in one order by one thread
    x, off, w, b, mask, kw = case(11, B=B, C=8, G=2, H=9, W=23)

    def run():
        a = [t.clone().requires_grad_() for t in (x, off, mask)]
        y = deform_conv2d_native(a[0], a[1], w, b, mask=a[2], **kw)
        return (y, *torch.autograd.grad(y.square().sum(), a))

    one = run()
    torch.set_num_threads(2)
    try:
        two = run()
    finally:
        torch.set_num_threads(1)
    for p, q in zip(one, two):
        assert torch.equal(p, q)


def test_non_finite_offsets_read_zero(kernel):
    # a NaN or infinite offset is a sample outside the image: zero, and zero gradients there
    x, off, w, b, mask, kw = case(5, C=4, G=1, H=5, W=11)
    off = off.clone()
    off[0, 0, 2, 3], off[0, 3, 1, 1], off[1, 5, 0, 0] = float("nan"), float("inf"), -float("inf")
    clean = off.clone()
    clean[0, 0, 2, 3], clean[0, 3, 1, 1], clean[1, 5, 0, 0] = 100.0, 100.0, -100.0  # far outside: zero
    a = off.clone().requires_grad_()
    got = deform_conv2d_native(x, a, w, b, mask=mask, **kw)
    assert torch.isfinite(got).all()
    assert rel(got, deform_conv2d_loop(x, clean, w, b, mask=mask, **kw)) <= 1e-5
    (g,) = torch.autograd.grad(got.sum(), [a])
    assert torch.isfinite(g).all() and g[0, 0, 2, 3] == 0 and g[0, 1, 2, 3] == 0


def raw_of(off, mask, rng):
    """The offset convolution's raw output for ``off`` and the logits of ``mask`` (Δy, Δx pairs,
    then logits), and that mask as the sigmoid of the logits, which reach ±30 and beyond."""
    logit = torch.logit(mask.clamp(1e-6, 1 - 1e-6)) * 2
    logit.view(-1)[torch.randint(logit.numel(), (max(1, logit.numel() // 20),), generator=rng)] *= 20
    return torch.cat([off, logit], dim=1), torch.sigmoid(logit)


@pytest.mark.parametrize("i", range(len(NATIVE_CASES)))
def test_native_raw_kernel_equals_per_pixel_loop_in_every_layout(kernel, i):
    # inference from the raw offset conv output: the layouts a convolution returns (NCHW,
    # channels-last) and a strided channel slice; float64 runs the scalar sigmoid, float32 AVX2's
    for dtype in (torch.float32, torch.float64):
        x, off, w, b, _, kw = case(500 + i, dtype=dtype, **NATIVE_CASES[i])
        raw, mask = raw_of(off, case(500 + i, dtype=dtype, **NATIVE_CASES[i])[4], torch.Generator().manual_seed(i))
        want = deform_conv2d_loop(x, off, w, b, mask=mask, **kw)
        wide = torch.cat([raw, raw[:, :5]], dim=1)
        for name, r in (("nchw", raw), ("channels-last", raw.contiguous(memory_format=torch.channels_last)),
                        ("channel slice", torch.cat([raw[:, :2], wide], dim=1)[:, 2:2 + raw.shape[1]])):
            with torch.no_grad():
                got = deform.deform_conv2d_native_raw(x.contiguous(memory_format=torch.channels_last), r, w, b, **kw)
            assert rel(got, want) <= 1e-5, (dtype, name)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_native_raw_kernel_takes_the_sigmoid_of_the_logits_as_torch_does(kernel, dtype):
    # a 1x1 kernel of weight 1 over an image of ones at zero offsets returns the mask itself
    logit = torch.cat([torch.linspace(-100, 100, 4001, dtype=dtype), torch.tensor([0.0, -87.5, 88.5], dtype=dtype)])
    n = logit.numel()
    raw = torch.cat([torch.zeros(1, 2, 1, n, dtype=dtype), logit.view(1, 1, 1, n)], dim=1)
    with torch.no_grad():
        got = deform.deform_conv2d_native_raw(torch.ones(1, 1, 1, n, dtype=dtype), raw,
                                              torch.ones(1, 1, 1, 1, dtype=dtype)).view(-1)
    want = torch.sigmoid(logit)
    assert torch.allclose(got, want, rtol=4 * torch.finfo(dtype).eps, atol=1e-37)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_native_raw_kernel_bounds_the_offsets_as_torch_tanh_does(kernel, dtype):
    # a 1x1 kernel of weight 1 over a ramp image I(y, x) = x reads x + Δx exactly (bilinear is
    # exact on a ramp): the kernel's b·(2·sigmoid(2Δ/b) − 1) must be torch's b·tanh(Δ/b)
    W, b = 512, 10.0
    dx = torch.linspace(-80, 80, W, dtype=dtype)
    raw = torch.stack([torch.zeros(W, dtype=dtype), dx, torch.full((W,), 50.0, dtype=dtype)]).view(1, 3, 1, W)
    ramp = torch.arange(W, dtype=dtype).view(1, 1, 1, W)
    with torch.no_grad():
        got = deform.deform_conv2d_native_raw(ramp, raw, torch.ones(1, 1, 1, 1, dtype=dtype), max_offset=b).view(-1)
        free = deform.deform_conv2d_native_raw(ramp, raw, torch.ones(1, 1, 1, 1, dtype=dtype)).view(-1)
    inside = slice(16, W - 16)
    want = torch.arange(W, dtype=dtype) + b * torch.tanh(dx / b)
    # a few ulps of the sample positions (up to 512: float32's ulp there is 6e-5), measured 3e-5 / 6e-14
    tol = 1.5e-4 if dtype == torch.float32 else 1e-12
    assert (got - want)[inside].abs().max() <= tol
    assert (free - torch.arange(W, dtype=dtype) - dx)[inside].abs().max() > 50  # unbounded it reads off the ramp's ends


@pytest.mark.parametrize("i", range(len(NATIVE_CASES)))
def test_native_raw_kernel_with_a_bound_equals_the_loop_at_the_bounded_offsets(kernel, i):
    for dtype, bound in ((torch.float32, 0.7), (torch.float64, 3.0)):
        x, off, w, b, m, kw = case(700 + i, dtype=dtype, **NATIVE_CASES[i])
        off = off * 4  # well past the bound
        raw, mask = raw_of(off, m, torch.Generator().manual_seed(i))
        want = deform_conv2d_loop(x, bound * torch.tanh(off / bound), w, b, mask=mask, **kw)
        with torch.no_grad():
            got = deform.deform_conv2d_native_raw(x, raw.contiguous(memory_format=torch.channels_last), w, b, **kw,
                                                  max_offset=bound)
        assert rel(got, want) <= 1e-5, (dtype, bound)


def test_native_raw_kernel_threads_give_the_same_bits_and_bad_shapes_are_refused(kernel):
    x, off, w, b, mask, kw = case(12, B=2, C=8, G=2, H=9, W=23)
    raw = raw_of(off, mask, torch.Generator().manual_seed(0))[0].contiguous(memory_format=torch.channels_last)
    with torch.no_grad():
        one = deform.deform_conv2d_native_raw(x, raw, w, b, **kw)
        torch.set_num_threads(2)
        try:
            two = deform.deform_conv2d_native_raw(x, raw, w, b, **kw)
        finally:
            torch.set_num_threads(1)
        assert torch.equal(one, two)
        with pytest.raises(ValueError, match="raw must be"):
            deform.deform_conv2d_native_raw(x, raw[:, 1:], w, b, **kw)


def test_module_runs_inference_on_the_raw_kernel_and_training_on_the_autograd_one(kernel, monkeypatch):
    if deform.backend() != "native":
        pytest.skip("torchvision's kernel is the model's here")
    m = learned_module(8, 8, 2)
    x = torch.randn(1, 8, 11, 19).contiguous(memory_format=torch.channels_last)
    guide = torch.randn(1, 8, 11, 19)  # NCHW: the cascade's guide in the model
    calls = []
    raw = deform.deform_conv2d_native_raw
    monkeypatch.setattr(deform, "deform_conv2d_native_raw", lambda *a, **k: calls.append(1) or raw(*a, **k))
    with torch.no_grad():
        fast = m(x, guide)
    assert calls == [1]
    trained = m(x, guide)  # parameters that want gradients: the split, the sigmoid and autograd
    assert calls == [1] and trained.requires_grad
    assert rel(fast, trained) <= 1e-5


def test_module_uses_the_native_kernel_and_equals_the_torch_one(kernel, monkeypatch):
    assert deform.backend() in ("native", "torchvision")
    m = learned_module(8, 8, 2)
    x, guide = torch.randn(2, 8, 11, 19), torch.randn(2, 8, 11, 19)
    with torch.no_grad():
        fast = m(x, guide)
        monkeypatch.setattr(deform, "_native_ok", lambda *t: False)
        slow = m(x, guide)
    assert rel(fast, slow) <= 1e-5


def test_build_is_cached_by_source_and_a_broken_compiler_is_one_line(kernel, tmp_path, monkeypatch):
    lib = native.build(tmp_path / "cache")
    assert lib.is_file() and native.build(tmp_path / "cache") == lib  # built once
    assert [p.name for p in (tmp_path / "cache").iterdir()] == [lib.name]  # no temporary left
    monkeypatch.setenv("CXX", str(tmp_path / "cxx"))
    (tmp_path / "cxx").write_text("#!/bin/sh\necho 'cxx: error: no space left on device' >&2\nexit 1\n")
    (tmp_path / "cxx").chmod(0o755)
    with pytest.raises(RuntimeError, match=r"^cxx failed on dcn_cpu\.cpp scan_cpu\.cpp: cxx: error: no space left on device$"):
        native.build(tmp_path / "other")
    assert list((tmp_path / "other").iterdir()) == []  # nothing half-written


def test_without_the_kernel_the_model_falls_back_to_pure_pytorch(tmp_path):
    # a process that cannot build it (no compiler on PATH, an empty cache) says why and runs
    code = ("from marinesnow.models import deform, native; import torch; "
            "m = deform.ModulatedDeformConv2d(4, 4, deformable_groups=2); "
            "y = m(torch.randn(1, 4, 5, 6), torch.randn(1, 4, 5, 6)); "
            "print(deform.backend(), y.shape[1], native.problem())")
    env = dict(os.environ, PATH=str(tmp_path), MARINESNOW_NATIVE_CACHE=str(tmp_path / "c"), CXX="")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split(None, 2) == ["torch", "4", "no C++ compiler (set CXX, or install g++)\n"]
    env = dict(os.environ, MARINESNOW_NATIVE="0")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert out.stdout.split(None, 2)[0] == "torch" and "MARINESNOW_NATIVE=0" in out.stdout
