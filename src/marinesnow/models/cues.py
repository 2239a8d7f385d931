"""Snow cues: two fixed (parameter-free) maps that say where a window's centre frame has snow,
for the gated head's alpha.

Marine snow is small, bright and moving. In a window ``(B, T, C, H, W)``:

* **spatial** — the white top-hat of the centre frame, ``centre − opening_k(centre)`` (grey
  opening with a ``k × k`` square: erosion, then dilation): what is brighter than everything
  within a flake's size around it. The minimum over the colour channels, since snow brightens
  every channel and a coloured detail (a red sponge) brightens one.
* **temporal** — per neighbour frame ``j``, ``centre − dilation_s(frame_j)``: what is brighter
  than the neighbour anywhere within ``s // 2`` pixels (the scene's motion between frames), the
  minimum over channels; then the median over the neighbours (a flake passing through one
  neighbour does not hide the centre's). The statistic the snow masks come from (the temporal
  median), made tolerant of a moving camera.

Both are clamped at zero, in the model's units (``[-1, 1]`` images: 1 = 127.5 grey levels),
times ``scale``. Measured on the out-of-domain items (``metrics.ood``), the spatial cue finds
flakes brighter than 30 levels at an ROC AUC of 0.84–0.95 on real SUBVO frames and 0.89–1.0 on
the renders; the temporal one is weaker (0.5–0.84: slow snow stays put between frames) but
independent of texture. The head learns how to combine them with the network's features.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

#: the cues' channels, in order
CUES = ("spatial", "temporal")


def running_max(x: torch.Tensor, k: int, dim: int) -> torch.Tensor:
    """The maximum over a centred window of ``k`` (odd) along ``dim`` (-1 or -2), nothing beyond the ends.

    Equals ``F.max_pool2d`` with a ``1 × k`` (``k × 1``) window, stride 1 and padding ``k // 2``,
    bit for bit, in ``O(log k)`` whole-tensor ``maximum`` ops: windows of 1, 2, 4, … ``w`` by
    doubling, then ``k = `` two windows of ``w ≥ k / 2`` overlapping. PyTorch's CPU max-pool
    compares every pixel's ``k × k`` neighbours one by one: a 9 × 9 window of a 672 × 384 frame took
    ~100 ms of one core (this: ~2 ms), and the cues' pools a sixth of the model's inference.
    """
    r = k // 2
    if r == 0:
        return x
    n = x.shape[dim]
    p = F.pad(x, (r, r, 0, 0) if dim == -1 else (0, 0, r, r), value=float("-inf"))
    w = 1
    while 2 * w <= k:  # p[i] := max over [i, i + 2w) of the padded row
        p = torch.maximum(p.narrow(dim, 0, p.shape[dim] - w), p.narrow(dim, w, p.shape[dim] - w))
        w *= 2
    return torch.maximum(p.narrow(dim, 0, n), p.narrow(dim, k - w, n))


def dilate(x: torch.Tensor, k: int) -> torch.Tensor:
    """Grey dilation of ``(N, C, H, W)`` with a ``k × k`` square (``k`` odd): a max-pool with
    stride 1 and padding ``k // 2``, separable (rows, then columns)."""
    return running_max(running_max(x, k, -1), k, -2)


def erode(x: torch.Tensor, k: int) -> torch.Tensor:
    """Grey erosion of ``(N, C, H, W)`` with a ``k × k`` square (``k`` odd; the border is not padded with values)."""
    return -dilate(-x, k)


def snow_cues(x: torch.Tensor, k: int = 9, s: int = 5, scale: float = 4.0) -> torch.Tensor:
    """``(B, T, C, H, W)`` window → ``(B, 2, H, W)``: the :data:`CUES` of its centre frame.

    With one frame the temporal cue is zero.
    """
    if k % 2 == 0 or s % 2 == 0:
        raise ValueError(f"the cues' windows must be odd, got k={k}, s={s}")
    B, T, C, H, W = x.shape
    c = x[:, T // 2]
    spatial = (c - dilate(erode(c, k), k)).amin(dim=1, keepdim=True)
    nbrs = [j for j in range(T) if j != T // 2]
    if nbrs:
        d = dilate(x[:, nbrs].reshape(B * len(nbrs), C, H, W), s).reshape(B, len(nbrs), C, H, W)
        per = (c.unsqueeze(1) - d).amin(dim=2)  # (B, T - 1, H, W)
        srt = per.sort(dim=1).values
        n = len(nbrs)
        temporal = 0.5 * (srt[:, (n - 1) // 2] + srt[:, n // 2])  # the median (mean of the middle two)
        temporal = temporal.unsqueeze(1)
    else:
        temporal = torch.zeros_like(spatial)
    return torch.cat([spatial, temporal], dim=1).clamp_min(0) * scale
