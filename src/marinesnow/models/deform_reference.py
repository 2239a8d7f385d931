"""The plain peers of :mod:`marinesnow.models.deform`'s kernels, kept for its tests and
benchmarks: :func:`deform_conv2d_simple` (vectorised, one ``grid_sample`` of a stacked grid) and
:func:`deform_conv2d_loop` (a slow, obvious per-pixel loop in float64, the tests' reference)."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch.nn.modules.utils import _pair

from .deform import _contract, _geometry, _out_size


def deform_conv2d_simple(input, offset, weight, bias=None, stride=1, padding=0, dilation=1, mask=None):
    """The first pure PyTorch kernel: one ``grid_sample`` of all groups, then one matrix product.

    Kept as the plain vectorised peer of :func:`deform_conv2d_torch` (tests, benchmarks).
    """
    (sh, sw), (ph, pw), (dh, dw), (B, C, H, W), (cout, cg, kh, kw), K, groups, (oh, ow), G = _geometry(
        input, offset, weight, mask, stride, padding, dilation)

    # Sampling positions in input pixels: (B, G, K, oh, ow) for rows and for columns.
    off = offset.reshape(B, G, K, 2, oh, ow)
    dt = offset.dtype
    ky = (torch.arange(kh, device=input.device, dtype=dt) * dh).repeat_interleave(kw)  # (K,)
    kx = (torch.arange(kw, device=input.device, dtype=dt) * dw).repeat(kh)
    by = torch.arange(oh, device=input.device, dtype=dt) * sh - ph
    bx = torch.arange(ow, device=input.device, dtype=dt) * sw - pw
    py = off[:, :, :, 0] + ky.view(1, 1, K, 1, 1) + by.view(1, 1, 1, oh, 1)
    px = off[:, :, :, 1] + kx.view(1, 1, K, 1, 1) + bx.view(1, 1, 1, 1, ow)

    x = input.reshape(B * G, C // G, H, W)
    # align_corners=True maps pixel p to -1 + 2p/(size-1); a 1-pixel axis gets a zero pixel
    # beside it, which is what the zero padding reads there anyway.
    if H == 1:
        x, H = F.pad(x, (0, 0, 0, 1)), 2
    if W == 1:
        x, W = F.pad(x, (0, 1)), 2
    grid = torch.stack((px * (2.0 / (W - 1)) - 1.0, py * (2.0 / (H - 1)) - 1.0), dim=-1)
    grid = grid.reshape(B * G, K * oh, ow, 2).to(input.dtype)
    cols = F.grid_sample(x, grid, mode="bilinear", padding_mode="zeros", align_corners=True)
    cols = cols.reshape(B, G, C // G, K, oh * ow)
    if mask is not None:
        cols = cols * mask.reshape(B, G, 1, K, oh * ow).to(cols.dtype)
    return _contract(cols.reshape(B, C * K, oh * ow), weight, bias, B, C, K, groups, cg, oh, ow)


def deform_conv2d_loop(input, offset, weight, bias=None, stride=1, padding=0, dilation=1, mask=None):
    """A slow, obvious per-pixel, per-tap loop (float64 inside): the tests' reference."""
    sh, sw = _pair(stride)
    ph, pw = _pair(padding)
    dh, dw = _pair(dilation)
    B, C, H, W = input.shape
    cout, cg, kh, kw = weight.shape
    groups = C // cg
    K = kh * kw
    oh, ow = _out_size(H, kh, sh, ph, dh), _out_size(W, kw, sw, pw, dw)
    G = offset.shape[1] // (2 * K)
    x = input.double()
    out = torch.zeros(B, cout, oh, ow, dtype=torch.float64)

    def pixel(b, c, yy, xx):
        return x[b, c, yy, xx] if 0 <= yy < H and 0 <= xx < W else 0.0

    def sample(b, c, y, xq):
        if y <= -1 or y >= H or xq <= -1 or xq >= W:
            return 0.0
        y0, x0 = math.floor(y), math.floor(xq)
        ly, lx = y - y0, xq - x0
        return ((1 - ly) * (1 - lx) * pixel(b, c, y0, x0) + (1 - ly) * lx * pixel(b, c, y0, x0 + 1)
                + ly * (1 - lx) * pixel(b, c, y0 + 1, x0) + ly * lx * pixel(b, c, y0 + 1, x0 + 1))

    for b in range(B):
        for o in range(cout):
            grp = o // (cout // groups)
            for oy in range(oh):
                for ox in range(ow):
                    acc = 0.0 if bias is None else float(bias[o])
                    for ci in range(cg):
                        c = grp * cg + ci
                        g = c // (C // G)
                        for i in range(kh):
                            for j in range(kw):
                                k = i * kw + j
                                y = oy * sh - ph + i * dh + float(offset[b, 2 * (g * K + k), oy, ox])
                                xq = ox * sw - pw + j * dw + float(offset[b, 2 * (g * K + k) + 1, oy, ox])
                                m = 1.0 if mask is None else float(mask[b, g * K + k, oy, ox])
                                acc += float(weight[o, ci, i, j]) * m * sample(b, c, y, xq)
                    out[b, o, oy, ox] = acc
    return out.to(input.dtype)
