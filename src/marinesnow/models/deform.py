"""Modulated deformable convolution (DCNv2), with ``torchvision.ops.deform_conv2d`` semantics.

:func:`deform_conv2d` takes the same arguments as torchvision's and gives the same result:

* ``input`` ``(B, C_in, H, W)``; ``weight`` ``(C_out, C_in / groups, kh, kw)``; ``bias`` ``(C_out,)``;
* ``offset`` ``(B, 2·G·kh·kw, H_out, W_out)``: for offset group ``g`` (input channels
  ``g·C_in/G …``) and kernel position ``k = i·kw + j``, channel ``2(g·kh·kw + k)`` is the row
  offset Δy and the next one the column offset Δx, in pixels;
* ``mask`` ``(B, G·kh·kw, H_out, W_out)`` or None (DCNv1): the modulation of each sample.

Output ``(B, C_out, H_out, W_out)``. Sample ``(g, k)`` of output pixel ``(y, x)`` reads the
input bilinearly at ``(y·s_h − p_h + i·d_h + Δy, x·s_w − p_w + j·d_w + Δx)``; neighbours of a
sample that fall outside the image count as zero, and a sample at or beyond one pixel outside
reads zero.

It uses torchvision's kernel when torchvision imports; otherwise, on the CPU, the compiled one
(:func:`deform_conv2d_native`: the samples from ``dcn_cpu.cpp``, see
:mod:`marinesnow.models.native`, then one matrix product with the weight) where it builds; and
otherwise the pure PyTorch one here (:func:`deform_conv2d_torch`: ``grid_sample`` with zero
padding and ``align_corners=True``, which is the same bilinear rule, then one matrix product),
so the model runs wherever torch does, with the same weights. :func:`backend` says which.
"""

from __future__ import annotations

import ctypes
import functools
import math
import threading

import torch
import torch.nn as nn
import torch.nn.functional as F
from torch.nn.modules.utils import _pair

from . import native


def _torchvision_deform_conv2d():
    try:
        from torchvision.ops import deform_conv2d
    except Exception:  # absent, or built against another torch ("operator torchvision::nms does not exist")
        return None
    return deform_conv2d


_TV = _torchvision_deform_conv2d()


def backend(device: str = "cpu") -> str:
    """Which kernel :func:`deform_conv2d` uses on ``device``: ``"torchvision"`` where
    torchvision imports, else on the CPU ``"native"`` (the compiled sampler of
    :mod:`marinesnow.models.native`) where it builds, else ``"torch"`` (pure PyTorch)."""
    if _TV is not None:
        return "torchvision"
    if torch.device(device).type == "cpu" and native.library() is not None:
        return "native"
    return "torch"


def deform_conv2d(input, offset, weight, bias=None, stride=1, padding=0, dilation=1, mask=None):
    """Deformable convolution v1/v2 (see the module docstring)."""
    if _TV is not None:
        return _TV(input, offset, weight, bias=bias, stride=stride, padding=padding, dilation=dilation, mask=mask)
    if _native_ok(input, offset, weight, bias, mask):
        return deform_conv2d_native(input, offset, weight, bias, stride, padding, dilation, mask)
    return deform_conv2d_torch(input, offset, weight, bias, stride, padding, dilation, mask)


def _raw_ok(*tensors) -> bool:  # deform_conv2d_native_raw applies: no gradient wanted, no torchvision
    return (_TV is None and not (torch.is_grad_enabled() and any(t is not None and t.requires_grad for t in tensors))
            and _native_ok(*tensors))


def _native_ok(*tensors) -> bool:
    ts = [t for t in tensors if t is not None]
    dt = ts[0].dtype
    return (dt in _NATIVE_DTYPES and all(t.device.type == "cpu" and t.dtype == dt for t in ts)
            and native.library() is not None)


_NATIVE_DTYPES = {torch.float32: "f32", torch.float64: "f64"}


class _SampleColumns(torch.autograd.Function):
    """``(input, offset, mask)`` → the masked samples ``(B, C·K, P)`` (row ``c·K + k``), with the
    compiled kernel both ways; first-order gradients only. ``input`` in any memory order
    (channels-last is read without a copy of its own), ``offset`` and ``mask`` contiguous."""

    @staticmethod
    def forward(ctx, input, offset, mask, dims, scratch=False):
        lib, dt = native.library(), _NATIVE_DTYPES[input.dtype]
        B, C, K, P = dims[0], dims[1], dims[5] * dims[6], dims[13] * dims[14]
        cols = _scratch((B, C * K, P), input.dtype) if scratch else torch.empty((B, C * K, P), dtype=input.dtype)
        getattr(lib, f"ms_dcn_forward_{dt}")(_i64(dims), input.data_ptr(), _i64(input.stride()), offset.data_ptr(),
                                             None if mask is None else mask.data_ptr(), cols.data_ptr(),
                                             torch.get_num_threads())
        ctx.save_for_backward(input, offset, mask)
        ctx.dims = dims
        return cols

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, gcols):
        input, offset, mask = ctx.saved_tensors
        lib, dt = native.library(), _NATIVE_DTYPES[input.dtype]
        gcols = gcols.contiguous()
        gx = torch.empty_like(input)
        goff = torch.empty_like(offset)
        gmask = None if mask is None else torch.empty_like(mask)
        getattr(lib, f"ms_dcn_backward_{dt}")(_i64(ctx.dims), input.data_ptr(), _i64(input.stride()), offset.data_ptr(),
                                              None if mask is None else mask.data_ptr(), gcols.data_ptr(),
                                              gx.data_ptr(), _i64(gx.stride()), goff.data_ptr(),
                                              None if gmask is None else gmask.data_ptr(), torch.get_num_threads())
        return gx, goff, gmask, None, None


_SCRATCH = threading.local()


def _scratch(shape, dtype) -> torch.Tensor:
    """A buffer of the calling thread, reused from call to call, for columns that live only
    within one :func:`deform_conv2d_native` call (no autograd): ~66 MB for a 640×360 tile of
    the tiny preset, which allocated afresh was paid for in page faults each call (half the
    sampling's time on this machine's VM)."""
    n = math.prod(shape)
    buf = getattr(_SCRATCH, "buf", None)
    if buf is None or buf.dtype != dtype or buf.numel() < n:
        _SCRATCH.buf = buf = None  # free the old one first
        _SCRATCH.buf = buf = torch.empty(n, dtype=dtype)
    return buf[:n].view(shape)


def _i64(values):
    return (ctypes.c_int64 * len(values))(*values)


def deform_conv2d_native(input, offset, weight, bias=None, stride=1, padding=0, dilation=1, mask=None):
    """The compiled CPU kernel: the samples from :mod:`marinesnow.models.native` (bilinear
    weights computed once per tap for all of a group's channels, no grid), then the same wide
    GEMM as :func:`deform_conv2d_torch`. float32/float64 CPU tensors; autograd to first order.
    Raises RuntimeError when the kernel could not be built (:func:`native.problem`)."""
    (sh, sw), (ph, pw), (dh, dw), (B, C, H, W), (cout, cg, kh, kw), K, groups, (oh, ow), G = _geometry(
        input, offset, weight, mask, stride, padding, dilation)
    if native.library() is None:
        raise RuntimeError(f"the native deformable kernel is unavailable: {native.problem()}")
    dt = input.dtype
    x, off = input, offset.to(dt).contiguous()
    m = None if mask is None else mask.to(dt).contiguous()
    dims = (B, C, H, W, G, kh, kw, sh, sw, ph, pw, dh, dw, oh, ow)
    # without autograd the columns die in this call: a reused buffer (see _scratch)
    scratch = not (torch.is_grad_enabled() and any(t is not None and t.requires_grad for t in (input, offset, weight, bias, mask)))
    cols = _SampleColumns.apply(x, off, m, dims, scratch)  # (B, C·K, P)
    return _contract(cols, weight, bias, B, C, K, groups, cg, oh, ow)


def deform_conv2d_native_raw(input, raw, weight, bias=None, stride=1, padding=0, dilation=1, max_offset=0.0):
    """:func:`deform_conv2d_native` without autograd from the offset conv's raw output ``(B, 3·G·K,
    H_out, W_out)``, any layout: Δy, Δx pairs, then mask logits (the kernel takes their sigmoid,
    and bounds the offsets to ``max_offset·tanh(Δ / max_offset)`` where ``max_offset`` > 0)."""
    K = weight.shape[2] * weight.shape[3]
    n = raw.shape[1] // 3
    if raw.shape[1] != 3 * n or n % K:
        raise ValueError(f"raw must be (B, 3·G·{K}, H_out, W_out), got {tuple(raw.shape)}")
    offset, mask = raw.split([2 * n, n], dim=1)  # views, for their shapes only
    (sh, sw), (ph, pw), (dh, dw), (B, C, H, W), (cout, cg, kh, kw), K, groups, (oh, ow), G = _geometry(
        input, offset, weight, mask, stride, padding, dilation)
    dt = input.dtype
    cols = _scratch((B, C * K, oh * ow), dt)
    getattr(native.library(), f"ms_dcn_forward_raw_{_NATIVE_DTYPES[dt]}")(
        _i64((B, C, H, W, G, kh, kw, sh, sw, ph, pw, dh, dw, oh, ow)), input.data_ptr(), _i64(input.stride()),
        raw.data_ptr(), _i64(raw.stride()), cols.data_ptr(), float(max_offset), torch.get_num_threads())
    return _contract(cols, weight, bias, B, C, K, groups, cg, oh, ow)


def _contract(cols, weight, bias, B, C, K, groups, cg, oh, ow):
    """The columns ``(B, C·K, P)`` times the weight, plus the bias: ``(B, C_out, oh, ow)``."""
    dt, cout, P = cols.dtype, weight.shape[0], oh * ow
    if groups == 1:
        w = weight.reshape(1, cout, C * K).expand(B, cout, C * K)
        out = torch.bmm(w, cols) if bias is None else torch.baddbmm(bias.to(dt).view(1, cout, 1).expand(B, cout, P), w, cols)
        return out.view(B, cout, oh, ow)
    out = torch.matmul(weight.reshape(groups, cout // groups, cg * K), cols.view(B, groups, cg * K, P))
    out = out.reshape(B, cout, oh, ow)
    if bias is not None:
        out = out + bias.view(1, -1, 1, 1)
    return out


def _out_size(size, k, s, p, d):
    return (size + 2 * p - d * (k - 1) - 1) // s + 1


def _geometry(input, offset, weight, mask, stride, padding, dilation):
    """The shapes both kernels work with, after checking that the operands agree."""
    sh, sw = _pair(stride)
    ph, pw = _pair(padding)
    dh, dw = _pair(dilation)
    B, C, H, W = input.shape
    cout, cg, kh, kw = weight.shape
    K = kh * kw
    groups = C // cg
    if cg * groups != C:
        raise ValueError(f"weight expects {cg} input channels per group, which does not divide {C}")
    oh, ow = _out_size(H, kh, sh, ph, dh), _out_size(W, kw, sw, pw, dw)
    if offset.shape[0] != B or offset.shape[1] % (2 * K) or offset.shape[2:] != (oh, ow):
        raise ValueError(f"offset must be (B={B}, 2·G·{K}, {oh}, {ow}), got {tuple(offset.shape)}")
    G = offset.shape[1] // (2 * K)
    if C % G:
        raise ValueError(f"{G} offset groups do not divide {C} input channels")
    if mask is not None and tuple(mask.shape) != (B, G * K, oh, ow):
        raise ValueError(f"mask must be ({B}, {G * K}, {oh}, {ow}), got {tuple(mask.shape)}")
    return (sh, sw), (ph, pw), (dh, dw), (B, C, H, W), (cout, cg, kh, kw), K, groups, (oh, ow), G


def deform_conv2d_torch(input, offset, weight, bias=None, stride=1, padding=0, dilation=1, mask=None):
    """The pure PyTorch kernel (any device, autograd through ``grid_sample``).

    Per offset group, one ``grid_sample`` of the group's channels at all ``kh·kw`` taps, the
    mask multiplied in, and one matrix product accumulated into a ``(B, C_out, P)`` result,
    returned as a contiguous ``(B, C_out, H_out, W_out)`` tensor. Compared
    with :func:`~marinesnow.models.deform_reference.deform_conv2d_simple` it never builds the ``(…, 2)`` grid by stacking (the input
    is read transposed, so the offsets' own (Δy, Δx) order is ``grid_sample``'s (x, y) order and
    each grid coordinate is one multiply-add into place, with a cached base), never
    concatenates the groups' columns (for ``groups == 1``), and, without autograd, applies the
    mask in place. 2.5-3x faster than the simple kernel at 384×384 on one CPU core
    (``bench/bench_model.py --deform``).
    """
    (sh, sw), (ph, pw), (dh, dw), (B, C, H, W), (cout, cg, kh, kw), K, groups, (oh, ow), G = _geometry(
        input, offset, weight, mask, stride, padding, dilation)
    P, Cgo = oh * ow, C // G
    dev, dt = input.device, input.dtype

    # NCHW throughout: grid_sample reads a channels-last input and the elementwise passes
    # read channels-last offsets and masks about twice as slowly (a no-op when already NCHW)
    x = input.contiguous()
    offset, mask = offset.contiguous(), None if mask is None else mask.contiguous()
    # align_corners=True maps pixel p to -1 + 2p/(size-1); a 1-pixel axis gets a zero pixel
    # beside it, which is what the zero padding reads there anyway.
    if H == 1:
        x, H = F.pad(x, (0, 0, 0, 1)), 2
    if W == 1:
        x, W = F.pad(x, (0, 1)), 2
    # grid_sample's grid is (x = last axis, y = second last); on the transposed input that is
    # (row, column), the order of the offsets: grid[..., c] = base[c] + scale[c] · offset[c].
    xt = x.transpose(2, 3)
    scale = (2.0 / (H - 1), 2.0 / (W - 1))
    base = _base_grid(kh, kw, sh, sw, ph, pw, dh, dw, oh, ow, H, W, dev, dt)  # (K, oh, ow) rows, columns
    off = offset.to(dt).reshape(B, G, K, 2, oh, ow)
    need_grad = torch.is_grad_enabled() and any(
        t is not None and t.requires_grad for t in (input, offset, weight, bias, mask))
    if need_grad:
        # unbind/split, not indexing: the backward of one unbind is one stack, that of each index
        # or slice a zero-filled full-size gradient (measured: a third of the training step's DCN time)
        grid = torch.stack([torch.add(b, o, alpha=a) for b, o, a in zip(base, off.unbind(3), scale)], dim=-1)
    else:  # written in place: two passes whose inner loop runs along a row (not along the pair)
        grid = torch.empty((B, G, K, oh, ow, 2), device=dev, dtype=dt)
        for c in (0, 1):
            torch.add(base[c], off[:, :, :, c], alpha=scale[c], out=grid[..., c])
    masks = None if mask is None else mask.to(dt).reshape(B, G, 1, K, P).unbind(1)
    grids, inputs = grid.unbind(1), xt.split(Cgo, dim=1)

    def columns(g):  # (B, C/G, K, P): the group's channels sampled at its taps, masked
        cols = F.grid_sample(inputs[g], grids[g].reshape(B, K * oh, ow, 2),
                             mode="bilinear", padding_mode="zeros", align_corners=True)
        cols = cols.view(B, Cgo, K, P)
        if masks is not None:
            cols = cols * masks[g] if need_grad else cols.mul_(masks[g])
        return cols

    if groups == 1:
        # out[b, o, p] = bias[o] + Σ_g weight[o, (g, c), k] · cols_g[b, (c, k), p]: a wide GEMM on
        # the columns as they lie. The pixel-major product (cols transposed on the left, out
        # (B, P, C_out)) reads them column-major; MKL's AVX2 path (AMD EPYC) took 10x as long
        # for it (56 vs 5.7 ms at 640x384, 36 -> 8 channels), half of the whole DCN's time.
        w = weight.reshape(cout, G, Cgo * K).unbind(1)
        out = (bias.to(dt).view(1, cout, 1) if bias is not None else torch.zeros((), device=dev, dtype=dt)
               ).expand(B, cout, P)
        for g in range(G):
            cols, wg = columns(g).reshape(B, Cgo * K, P), w[g].expand(B, cout, Cgo * K)
            out = out.baddbmm_(wg, cols) if g and not need_grad else torch.baddbmm(out, wg, cols)
        return out.view(B, cout, oh, ow)
    # grouped convolution: all columns, then (B, groups, C/groups · K, P) against
    # (groups, C_out/groups, C/groups · K)
    return _contract(torch.cat([columns(g) for g in range(G)], dim=1).reshape(B, C * K, P), weight, bias, B, C, K,
                     groups, cg, oh, ow)


class ModulatedDeformConv2d(nn.Module):
    """DCNv2 with its offsets and masks predicted from a guide feature (EDVR's DCNv2Pack).

    ``forward(x, guide)``: a 3×3 conv of ``guide`` gives, per deformable group and kernel
    tap, an offset (Δy, Δx) and a mask logit; it starts at zero (offsets 0, masks ½), so the
    layer starts as a plain convolution. ``max_offset`` ``m`` > 0 bounds the offsets smoothly,
    ``m·tanh(Δ / m)`` (BasicVSR++'s ``max_residue_magnitude``): alignment cannot wander off
    to sample pixels tens of pixels away, as an unbounded DCN can late in training.
    """

    def __init__(self, in_ch: int, out_ch: int, kernel_size: int = 3, stride: int = 1, padding: int = 1,
                 dilation: int = 1, deformable_groups: int = 8, guide_ch: int | None = None, max_offset: float = 0.0):
        super().__init__()
        if in_ch % deformable_groups:
            raise ValueError(f"{deformable_groups} deformable groups do not divide {in_ch} channels")
        self.stride, self.padding, self.dilation = stride, padding, dilation
        self.groups, self.max_offset = deformable_groups, float(max_offset)
        self.weight = nn.Parameter(torch.empty(out_ch, in_ch, kernel_size, kernel_size))
        self.bias = nn.Parameter(torch.zeros(out_ch))
        nn.init.uniform_(self.weight, -1 / math.sqrt(in_ch * kernel_size ** 2), 1 / math.sqrt(in_ch * kernel_size ** 2))
        k2 = kernel_size * kernel_size
        self.conv_offset = nn.Conv2d(guide_ch or in_ch, deformable_groups * 3 * k2, 3, 1, 1)
        nn.init.zeros_(self.conv_offset.weight)
        nn.init.zeros_(self.conv_offset.bias)

    def forward(self, x: torch.Tensor, guide: torch.Tensor) -> torch.Tensor:
        # NCHW, what the pure PyTorch kernel reads fastest: a channels-last guide is converted,
        # not the conv's output, which has ~7x the channels (a channels-last to NCHW copy is
        # slow). A fused variant (grid straight from a channels-last conv, taps pixel-major)
        # was measured ~7% slower end to end: the matmul then needs a permuted copy.
        if _raw_ok(x, guide, self.weight, self.bias):  # inference on the native kernel, which reads any layout:
            # the offset conv channels-last, its fast layout in oneDNN (~1.3x at 8 -> 54 channels)
            o = self.conv_offset(guide.contiguous(memory_format=torch.channels_last))
            y = deform_conv2d_native_raw(x, o, self.weight, self.bias, self.stride, self.padding, self.dilation,
                                         self.max_offset)  # bounded in the kernel: +~5 ms a call at 640x384, a tanh pass over o 75 ms
            # in x's layout, as a convolution's: the convolutions after it run ~1.5x faster channels-last
            cl = x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous()
            return y.contiguous(memory_format=torch.channels_last) if cl else y
        o = self.conv_offset(guide.contiguous())
        n = self.groups * self.weight.shape[2] * self.weight.shape[3]
        offset, mask = o.split([2 * n, n], dim=1)  # split, not slices: see deform_conv2d_torch
        mask = torch.sigmoid(mask)
        if self.max_offset:
            offset = torch.tanh(offset / self.max_offset) * self.max_offset
        return deform_conv2d(x, offset, self.weight, self.bias, self.stride, self.padding, self.dilation, mask)


@functools.lru_cache(maxsize=8)  # a few sizes per tile: the pyramid levels
def _base_grid(kh, kw, sh, sw, ph, pw, dh, dw, oh, ow, H, W, device, dtype) -> tuple[torch.Tensor, torch.Tensor]:
    """Rows and columns ``(kh·kw, oh, ow)`` of the taps at zero offset, in ``grid_sample``'s
    ``align_corners=True`` coordinates (−1 … 1 over ``H`` rows and ``W`` columns)."""
    K = kh * kw
    ky = (torch.arange(kh, dtype=torch.float64) * dh).repeat_interleave(kw)
    kx = (torch.arange(kw, dtype=torch.float64) * dw).repeat(kh)
    by = torch.arange(oh, dtype=torch.float64) * sh - ph
    bx = torch.arange(ow, dtype=torch.float64) * sw - pw
    rows = ((ky.view(K, 1, 1) + by.view(1, oh, 1)) * (2.0 / (H - 1)) - 1.0).expand(K, oh, ow)
    cols = ((kx.view(K, 1, 1) + bx.view(1, 1, ow)) * (2.0 / (W - 1)) - 1.0).expand(K, oh, ow)
    return (rows.to(device=device, dtype=dtype).contiguous(), cols.to(device=device, dtype=dtype).contiguous())
