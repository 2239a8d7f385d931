"""Building blocks of the enhancement U-Net. Tensors are ``(B, C, H, W)`` unless stated."""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from .ss2d import SS2D


class LayerNorm2d(nn.LayerNorm):
    """LayerNorm over the channels of a ``(B, C, H, W)`` tensor."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return super().forward(x.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)


class ChannelCrossAttention(nn.Module):
    """Restormer's transposed (channel) attention, with queries from a second input.

    Keys and values from ``x``, queries from ``guide`` (1×1 then depthwise 3×3 convs); per
    head a ``C/h × C/h`` attention over channels of L2-normalised features with a learned
    temperature, so the cost is linear in the pixel count.
    """

    def __init__(self, dim: int, heads: int, bias: bool = True):
        super().__init__()
        if dim % heads:
            raise ValueError(f"{heads} heads do not divide {dim} channels")
        self.heads = heads
        self.temperature = nn.Parameter(torch.ones(heads, 1, 1))
        self.kv = nn.Conv2d(dim, 2 * dim, 1, bias=bias)
        self.kv_dwconv = nn.Conv2d(2 * dim, 2 * dim, 3, padding=1, groups=2 * dim, bias=bias)
        self.q = nn.Conv2d(dim, dim, 1, bias=bias)
        self.q_dwconv = nn.Conv2d(dim, dim, 3, padding=1, groups=dim, bias=bias)
        self.project_out = nn.Conv2d(dim, dim, 1, bias=bias)

    def forward(self, x: torch.Tensor, guide: torch.Tensor) -> torch.Tensor:
        B, C, H, W = x.shape
        k, v = self.kv_dwconv(self.kv(x)).chunk(2, dim=1)
        q = self.q_dwconv(self.q(guide))
        q, k, v = (t.reshape(B, self.heads, C // self.heads, H * W) for t in (q, k, v))
        q, k = F.normalize(q, dim=-1), F.normalize(k, dim=-1)
        attn = (q @ k.transpose(-2, -1) * self.temperature).softmax(dim=-1)
        return self.project_out((attn @ v).reshape(B, C, H, W))


class GatedDconvFFN(nn.Module):
    """Restormer's gated depthwise-conv feed-forward: ``GELU(a) · b`` of a 1×1 + dw 3×3 projection."""

    def __init__(self, dim: int, expansion: float = 2.66, bias: bool = True):
        super().__init__()
        hidden = int(dim * expansion)
        self.project_in = nn.Conv2d(dim, 2 * hidden, 1, bias=bias)
        self.dwconv = nn.Conv2d(2 * hidden, 2 * hidden, 3, padding=1, groups=2 * hidden, bias=bias)
        self.project_out = nn.Conv2d(hidden, dim, 1, bias=bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        a, b = self.dwconv(self.project_in(x)).chunk(2, dim=1)
        return self.project_out(F.gelu(a) * b)


class CrossAttentionBlock(nn.Module):
    """BVI-Mamba's feature-attention block: a Restormer block whose queries come from the guide.

    ``x → n = LN(x); s = LN(conv1×1(guide)); n + attn(n, s) = r; r + FFN(LN(r))``. As in the
    public code, the attention's residual is the normalised input.
    """

    def __init__(self, dim: int, heads: int, ffn_expansion: float = 2.66, bias: bool = True):
        super().__init__()
        self.conv1 = nn.Conv2d(dim, dim, 1)
        self.norm1 = LayerNorm2d(dim)
        self.attn = ChannelCrossAttention(dim, heads, bias)
        self.norm2 = LayerNorm2d(dim)
        self.ffn = GatedDconvFFN(dim, ffn_expansion, bias)

    def forward(self, x: torch.Tensor, guide: torch.Tensor | None = None) -> torch.Tensor:
        guide = x if guide is None else guide
        r = self.norm1(x)
        r = r + self.attn(r, self.norm1(self.conv1(guide)))
        return r + self.ffn(self.norm2(r))


class DconvFFN(nn.Module):
    """Pre-norm depthwise-conv feed-forward: LN → 1×1 (×mult) → GELU → dw 3×3 → GELU → 1×1."""

    def __init__(self, dim: int, mult: int = 4):
        super().__init__()
        self.norm = LayerNorm2d(dim)
        h = dim * mult
        self.net = nn.Sequential(
            nn.Conv2d(dim, h, 1, bias=False), nn.GELU(),
            nn.Conv2d(h, h, 3, padding=1, groups=h, bias=False), nn.GELU(),
            nn.Conv2d(h, dim, 1, bias=False),
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(self.norm(x))


class MambaBlock(nn.Module):
    """One block of the enhancement U-Net: channel cross-attention → SS2D → dw-conv FFN.

    ``y = attn_block(x); x = x + SS2D(y); x = x + FFN(x)`` (the public code's data flow: the
    attention block feeds the scan; the skip around the scan is the block's input).
    """

    def __init__(self, dim: int, heads: int, d_state: int = 16, expand: int = 2, ffn_expansion: float = 2.66,
                 ffn_mult: int = 4, scan_backend: str = "auto"):
        super().__init__()
        self.attn = CrossAttentionBlock(dim, heads, ffn_expansion)
        self.ss2d = SS2D(dim, d_state=d_state, expand=expand, scan_backend=scan_backend)
        self.ffn = DconvFFN(dim, ffn_mult)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        y = self.attn(x)
        x = x + self.ss2d(y.permute(0, 2, 3, 1)).permute(0, 3, 1, 2)
        return x + self.ffn(x)


class PatchEmbed(nn.Module):
    """Non-overlapping ``p×p`` patches → ``embed`` channels (a strided conv), optionally LayerNorm'd."""

    def __init__(self, in_ch: int, embed: int, patch: int = 4, norm: bool = True):
        super().__init__()
        self.proj = nn.Conv2d(in_ch, embed, patch, stride=patch)
        self.norm = LayerNorm2d(embed) if norm else nn.Identity()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.norm(self.proj(x))


class PatchMerging(nn.Module):
    """Halve the resolution, double the channels: 2×2 space-to-depth → LayerNorm → linear (4C → 2C)."""

    def __init__(self, dim: int):
        super().__init__()
        self.norm = LayerNorm2d(4 * dim)
        self.reduction = nn.Conv2d(4 * dim, 2 * dim, 1, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.reduction(self.norm(F.pixel_unshuffle(x, 2)))


class DualUpsample(nn.Module):
    """SUNet's dual up-sampling: pixel-shuffle and bilinear branches, fused by a 1×1 conv."""

    def __init__(self, in_ch: int, out_ch: int, factor: int):
        super().__init__()
        self.factor = factor
        self.up_p = nn.Sequential(
            nn.Conv2d(in_ch, out_ch * factor * factor, 1, bias=False), nn.PReLU(),
            nn.PixelShuffle(factor), nn.Conv2d(out_ch, out_ch, 1, bias=False),
        )
        self.up_b = nn.Sequential(nn.Conv2d(in_ch, in_ch, 1), nn.PReLU())
        self.up_b_out = nn.Conv2d(in_ch, out_ch, 1, bias=False)
        self.fuse = nn.Conv2d(2 * out_ch, out_ch, 1, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        b = F.interpolate(self.up_b(x), scale_factor=self.factor, mode="bilinear", align_corners=False)
        return self.fuse(torch.cat([self.up_p(x), self.up_b_out(b)], dim=1))
