"""What a trained model's alignment does: the offsets its deformable convolutions predict.

EDVR's PCD alignment is known to diverge in training: the offsets of a DCN grow to tens of
pixels and its masks close, and the layer stops aligning anything (BasicSR warns when a DCN's
mean absolute offset exceeds 50 px; BasicVSR++ bounds its offsets for this reason). A static
scene is the plainest check: five identical frames need no alignment, so every offset should
be near zero.

:func:`alignment_offsets` runs the model on one window and returns, per deformable convolution
in the order of the pyramid (coarse to fine, then the cascade), the mean absolute offset in
pixels and the share of taps whose mask is open (> 0.01).
"""

from __future__ import annotations

import torch

from .deform import ModulatedDeformConv2d

#: BasicSR's threshold: a mean absolute offset above this means the alignment has diverged.
DIVERGED_PX = 50.0
OPEN_MASK = 0.01


def _dcn_names(model: torch.nn.Module) -> dict[ModulatedDeformConv2d, str]:
    """``pcd.dcn.<i>`` → ``level <i>`` (0 = full resolution), ``pcd.cas_dcn`` → ``cascade``."""
    names = {}
    for name, m in model.named_modules():
        if isinstance(m, ModulatedDeformConv2d):
            parts = name.split(".")
            if parts[-1] == "cas_dcn":
                names[m] = "cascade"
            elif len(parts) >= 2 and parts[-2] == "dcn":
                names[m] = f"level {parts[-1]}"
            else:
                names[m] = name
    return names


@torch.no_grad()
def alignment_offsets(model: torch.nn.Module, window: torch.Tensor) -> dict[str, dict]:
    """``{name: {"mean_abs_offset_px", "open_taps"}}`` for each deformable convolution of
    ``model`` on ``window`` ``(B, T, 3, H, W)`` (the model's input range), over every frame it
    aligns; names ``level 2`` (¼ resolution), ``level 1``, ``level 0`` (full), ``cascade``, and
    ``"diverged"`` where the mean exceeds :data:`DIVERGED_PX`."""
    names = _dcn_names(model)
    sums: dict[str, list[float]] = {}
    hooks = []

    def record(dcn):
        k2 = dcn.weight.shape[2] * dcn.weight.shape[3]
        n = dcn.groups * k2

        def hook(_module, _inputs, raw):
            raw = raw.float()
            s = sums.setdefault(names[dcn], [0.0, 0.0, 0])
            off = raw[:, :2 * n]
            if dcn.max_offset:  # what the layer samples with (ModulatedDeformConv2d.max_offset)
                off = torch.tanh(off / dcn.max_offset) * dcn.max_offset
            s[0] += off.abs().mean().item()
            s[1] += (torch.sigmoid(raw[:, 2 * n:]) > OPEN_MASK).float().mean().item()
            s[2] += 1
        return hook

    for dcn in names:
        hooks.append(dcn.conv_offset.register_forward_hook(record(dcn)))
    was_training = model.training
    try:
        model.eval()
        model(window)
    finally:
        model.train(was_training)
        for h in hooks:
            h.remove()
    order = {n: i for i, n in enumerate(["level 2", "level 1", "level 0", "cascade"])}
    return {k: {"mean_abs_offset_px": s[0] / s[2], "open_taps": s[1] / s[2], "diverged": s[0] / s[2] > DIVERGED_PX}
            for k, s in sorted(sums.items(), key=lambda kv: order.get(kv[0], 9))}


def diverged(stats: dict[str, dict]) -> list[str]:
    """The names in :func:`alignment_offsets`' result whose mean offset exceeds :data:`DIVERGED_PX`."""
    return [k for k, s in stats.items() if s["diverged"]]
