"""Modulated deformable convolution: the pure PyTorch kernel against an obvious per-pixel loop,
its gradients, and (where torchvision imports) torchvision's own kernel."""

from __future__ import annotations

import pytest
import torch
import torch.nn.functional as F

from marinesnow.models.deform import (
    ModulatedDeformConv2d,
    deform_conv2d_loop,
    deform_conv2d_simple,
    deform_conv2d_torch,
)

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


def test_module_equals_loop_reference_with_learned_offsets():
    torch.manual_seed(3)
    m = ModulatedDeformConv2d(8, 6, deformable_groups=4)
    with torch.no_grad():
        m.conv_offset.weight.normal_(0, 0.3)
        m.conv_offset.bias.normal_(0, 1.0)
    x, guide = torch.randn(2, 8, 7, 9), torch.randn(2, 8, 7, 9)
    with torch.no_grad():
        o = m.conv_offset(guide)
        want = deform_conv2d_loop(x, o[:, :72], m.weight, m.bias, 1, 1, 1, torch.sigmoid(o[:, 72:]))
        for fmt in (torch.contiguous_format, torch.channels_last):
            got = m(x.contiguous(memory_format=fmt), guide.contiguous(memory_format=fmt))
            assert rel(got, want) <= 1e-5
