"""SS2D: the 2-D selective scan block of VMamba, as BVI-Mamba uses it.

The image is read as four sequences (row-major, column-major and both reversed), each
scanned by its own selective-scan parameters; the four outputs are mapped back to row-major
order and summed (cross-scan → scan → cross-merge).
"""

from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from .scan import selective_scan

K_DIRECTIONS = 4


def cross_scan(x: torch.Tensor) -> torch.Tensor:
    """``(B, D, H, W)`` → ``(B, 4, D, H·W)``: rows, columns, rows reversed, columns reversed."""
    rows = x.flatten(2)
    cols = x.transpose(2, 3).flatten(2)
    fwd = torch.stack([rows, cols], dim=1)
    return torch.cat([fwd, fwd.flip(-1)], dim=1)


def cross_merge(y: torch.Tensor, H: int, W: int) -> torch.Tensor:
    """Inverse of :func:`cross_scan`, summed: ``(B, 4, D, H·W)`` → ``(B, D, H·W)`` in row-major order."""
    B, _, D, L = y.shape
    y = y[:, :2] + y[:, 2:].flip(-1)
    cols = y[:, 1].reshape(B, D, W, H).transpose(2, 3).reshape(B, D, L)
    return y[:, 0] + cols


class SS2D(nn.Module):
    """``(B, H, W, C)`` → ``(B, H, W, C)``.

    in-projection to ``x, z`` (``d_inner = expand·C`` each) → depthwise conv + SiLU on ``x`` →
    per-direction projections to ``Δ`` (rank ``⌈C/16⌉``), ``B``, ``C`` (``d_state`` each) → selective
    scan (``A = −exp(A_log)``, skip ``D``, softplus on ``Δ``) → cross-merge → LayerNorm →
    gate by ``SiLU(z)`` → out-projection.
    """

    def __init__(self, d_model: int, d_state: int = 16, expand: int = 2, dt_rank: int | None = None,
                 d_conv: int = 3, dt_min: float = 1e-3, dt_max: float = 0.1, dt_init_floor: float = 1e-4,
                 conv_bias: bool = True, bias: bool = False, scan_backend: str = "auto"):
        super().__init__()
        self.d_model, self.d_state = d_model, d_state
        self.d_inner = int(expand * d_model)
        self.dt_rank = math.ceil(d_model / 16) if dt_rank is None else dt_rank
        self.scan_backend = scan_backend
        di, r, n, K = self.d_inner, self.dt_rank, d_state, K_DIRECTIONS
        self.in_proj = nn.Linear(d_model, 2 * di, bias=bias)
        self.conv2d = nn.Conv2d(di, di, d_conv, padding=(d_conv - 1) // 2, groups=di, bias=conv_bias)
        bound = 1 / math.sqrt(di)
        self.x_proj_weight = nn.Parameter(torch.empty(K, r + 2 * n, di).uniform_(-bound, bound))
        std = r ** -0.5
        self.dt_projs_weight = nn.Parameter(torch.empty(K, di, r).uniform_(-std, std))
        # Δ bias so that softplus(bias) spans [dt_min, dt_max] log-uniformly (Mamba's init)
        dt = torch.exp(torch.rand(K, di) * (math.log(dt_max) - math.log(dt_min)) + math.log(dt_min))
        dt = dt.clamp(min=dt_init_floor)
        self.dt_projs_bias = nn.Parameter(dt + torch.log(-torch.expm1(-dt)))
        # S4D-real: A = -(1 … n) for every channel and direction
        self.A_logs = nn.Parameter(torch.log(torch.arange(1, n + 1, dtype=torch.float32)).repeat(K * di, 1))
        self.Ds = nn.Parameter(torch.ones(K * di))
        self.out_norm = nn.LayerNorm(di)
        self.out_proj = nn.Linear(di, d_model, bias=bias)

    def scan(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, d_inner, H, W)`` → ``(B, d_inner, H·W)`` (four directions, merged)."""
        B, D, H, W = x.shape
        L, K, n, r = H * W, K_DIRECTIONS, self.d_state, self.dt_rank
        xs = cross_scan(x)  # (B, K, D, L)
        x_dbl = torch.einsum("bkdl,kcd->bkcl", xs, self.x_proj_weight)
        dts, Bs, Cs = torch.split(x_dbl, [r, n, n], dim=2)
        dts = torch.einsum("bkrl,kdr->bkdl", dts, self.dt_projs_weight)
        y = selective_scan(
            xs.float().reshape(B, K * D, L), dts.float().reshape(B, K * D, L),
            -torch.exp(self.A_logs.float()), Bs.float().contiguous(), Cs.float().contiguous(), self.Ds.float(),
            delta_bias=self.dt_projs_bias.float().reshape(-1), delta_softplus=True, backend=self.scan_backend,
        ).reshape(B, K, D, L)
        return cross_merge(y, H, W)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        B, H, W, _ = x.shape
        xz = self.in_proj(x)
        u, z = xz.chunk(2, dim=-1)
        u = F.silu(self.conv2d(u.permute(0, 3, 1, 2).contiguous()))
        y = self.scan(u).transpose(1, 2).reshape(B, H, W, self.d_inner)
        y = self.out_norm(y.to(z.dtype)) * F.silu(z)
        return self.out_proj(y)
