"""BVI-Mamba (Lin et al. 2024, arXiv 2407.03535): an EDVR alignment front end, then a U-Net of
channel cross-attention + SS2D blocks. Fully convolutional: any ``H×W``."""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from .blocks import DualUpsample, LayerNorm2d, MambaBlock, PatchEmbed, PatchMerging
from .cues import CUES, snow_cues
from .pcd import AlignmentFrontEnd
from .presets import ModelConfig
from .ss2d import SS2D


class EnhancementUNet(nn.Module):
    """``(B, 3, H, W)`` → ``(B, 3, H, W)``, ``H, W`` multiples of ``patch · 2^(stages − 1)``.

    conv 3×3 → patch embedding (``/patch``) → encoder stages of :class:`MambaBlock` with patch
    merging between them (``×2`` channels, ``/2`` resolution) → LayerNorm → dual up-sampling →
    decoder stages, each fed the concatenation of the up-sampled features and the encoder's
    input at that resolution (linear 2C → C) → LayerNorm → dual up-sampling ``×patch`` → conv 3×3.
    """

    def __init__(self, cfg: ModelConfig, scan_backend: str = "auto"):
        super().__init__()
        e, S = cfg.embed_dim, len(cfg.depths)
        dims = [e * 2 ** i for i in range(S)]

        def stage(i):
            return nn.Sequential(*[MambaBlock(dims[i], cfg.heads[i], cfg.d_state, cfg.ssm_expand, cfg.ffn_expansion,
                                              cfg.ffn_mult, scan_backend) for _ in range(cfg.depths[i])])

        self.conv_in = nn.Conv2d(cfg.in_ch, e, 3, 1, 1)
        self.patch_embed = PatchEmbed(e, e, cfg.patch_size, cfg.patch_norm)
        self.encoder = nn.ModuleList([stage(i) for i in range(S)])
        self.merges = nn.ModuleList([PatchMerging(dims[i]) for i in range(S - 1)])
        self.norm = LayerNorm2d(dims[-1])
        self.ups = nn.ModuleList([DualUpsample(2 * dims[i], dims[i], 2) for i in range(S - 2, -1, -1)])
        self.concat = nn.ModuleList([nn.Conv2d(2 * dims[i], dims[i], 1) for i in range(S - 2, -1, -1)])
        self.decoder = nn.ModuleList([stage(i) for i in range(S - 2, -1, -1)])
        self.norm_up = LayerNorm2d(e)
        self.final_up = DualUpsample(e, e, cfg.patch_size)
        self.conv_out = nn.Conv2d(e, cfg.in_ch, 3, 1, 1, bias=False)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv_out(self.features(x))

    def features(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, 3, H, W)`` → the full-resolution features ``(B, embed_dim, H, W)`` before ``conv_out``."""
        x = self.patch_embed(self.conv_in(x))
        skips = []
        for i, blocks in enumerate(self.encoder):
            skips.append(x)  # the stage's input (as in the public code)
            x = blocks(x)
            if i < len(self.merges):
                x = self.merges[i](x)
        x = self.norm(x)
        for up, concat, blocks, skip in zip(self.ups, self.concat, self.decoder, reversed(skips[:-1])):
            x = blocks(concat(torch.cat([up(x), skip], dim=1)))
        return self.final_up(self.norm_up(x))


class BVIMamba(nn.Module):
    """``(B, T, 3, H, W)`` in [-1, 1] → the restored centre frame ``(B, 3, H, W)`` (not clamped).

    ``front = centre + alignment front end``; ``out = front + U-Net(front)`` (with
    ``cfg.residual``; the public code returns ``U-Net(front)`` alone). With ``cfg.head ==
    "gated"`` a small head predicts the snow alpha ``g = σ(alpha_head(features, front, centre))``
    and ``out = centre + g · (out − centre)``: the centre input passes through wherever ``g`` is 0
    (with ``cfg.darken_only``, ``out − centre`` clamped at 0: the gate only darkens; with
    ``cfg.alpha_floor``, ``g`` below the floor is 0 and the rest rescaled to [0, 1]).

    The input is padded (edge replication) to a multiple of ``cfg.multiple`` inside and the
    output cropped back, so any size works and nothing about it is fixed at construction.
    """

    def __init__(self, cfg: ModelConfig, scan_backend: str = "auto"):
        super().__init__()
        self.config = cfg
        self.frontend = AlignmentFrontEnd(cfg.frames, cfg.in_ch, cfg.num_feat, cfg.deformable_groups,
                                          cfg.extract_blocks, cfg.reconstruct_blocks, cfg.offset_bound)
        self.unet = EnhancementUNet(cfg, scan_backend)
        self.apply(_init_linear)
        if cfg.residual:
            # The refinement starts at zero: the untrained U-Net adds nothing to the front end's
            # output. (Zeroing the front end's last conv as well would return the centre frame
            # exactly, but it starves the whole front end of gradient for the first many steps.)
            nn.init.zeros_(self.unet.conv_out.weight)
        if cfg.head == "gated":
            e = cfg.embed_dim
            cues = len(CUES) if cfg.snow_cues else 0
            self.alpha_head = nn.Sequential(nn.Conv2d(e + 2 * cfg.in_ch + cues, e, 3, 1, 1), nn.GELU(),
                                            nn.Conv2d(e, 1, 3, 1, 1))
            nn.init.constant_(self.alpha_head[-1].bias, cfg.alpha_bias)

    @property
    def num_frames(self) -> int:
        """Frames per input window (odd; the centre one is restored)."""
        return self.config.frames

    def set_scan_backend(self, backend: str) -> BVIMamba:
        for m in self.modules():
            if isinstance(m, SS2D):
                m.scan_backend = backend
        return self

    def _pad(self, x: torch.Tensor) -> torch.Tensor:
        """``(N, C, H, W)`` padded (edge replication) to a multiple of ``cfg.multiple``."""
        m = self.config.multiple
        ph, pw = (-x.shape[-2]) % m, (-x.shape[-1]) % m
        return F.pad(x, (0, pw, 0, ph), mode="replicate") if ph or pw else x

    def _refine(self, front: torch.Tensor, centre: torch.Tensor, H: int, W: int, return_alpha: bool = False,
                return_restored: bool = False, window: torch.Tensor | None = None):
        feats = self.unet.features(front)
        out = self.unet.conv_out(feats)
        if self.config.residual:
            # the U-Net refines the front end's full-resolution output rather than replacing it:
            # its patch-4 bottleneck alone cannot place pixel-sized corrections (snow flakes)
            out = out + front
        restored, logit = out[..., :H, :W], None
        if self.config.head == "gated":
            parts = [feats, front, centre]
            if self.config.snow_cues:
                parts.append(snow_cues(window))
            logit = self.alpha_head(torch.cat(parts, dim=1))
            change = out - centre
            if self.config.darken_only:
                change = change.clamp_max(0.0)
            g = torch.sigmoid(logit)
            if self.config.alpha_floor:
                f = self.config.alpha_floor
                g = ((g - f) / (1.0 - f)).clamp_min(0.0)
            out = centre + g * change
            logit = logit[..., :H, :W]
        out = out[..., :H, :W]
        if return_restored:
            return out, logit, restored
        return (out, logit) if return_alpha else out

    def forward(self, x: torch.Tensor, return_alpha: bool = False, return_restored: bool = False):
        """``return_alpha``: also the snow alpha's logits ``(B, 1, H, W)`` (None for the image head);
        ``return_restored``: ``(out, logits, restored)``, the restoration before the gate too."""
        B, T, C, H, W = x.shape
        if T != self.config.frames:
            raise ValueError(f"the model takes {self.config.frames} frames, got {T}")
        xp = self._pad(x.reshape(B, T * C, H, W))
        x = xp.reshape(B, T, C, *xp.shape[-2:])
        front = self.frontend(x)  # the centre frame plus the aligned correction
        return self._refine(front, x[:, T // 2], H, W, return_alpha, return_restored, window=x)

    # Video: a frame is part of T consecutive windows; what the model computes of a frame alone
    # (its feature pyramid) is computed once with frame_features and reused by forward_features.

    def frame_features(self, frames: torch.Tensor) -> list[torch.Tensor]:
        """``(N, 3, H, W)`` → the per-frame features :meth:`forward_features` takes (padded inside)."""
        return self.frontend.frame_features(self._pad(frames))

    def forward_features(self, feats: list[list[torch.Tensor]], centre: torch.Tensor,
                         window: torch.Tensor | None = None) -> torch.Tensor:
        """``forward`` of a window from its ``T`` frames' :meth:`frame_features` (batch ``B`` each)
        and its centre frame ``(B, 3, H, W)`` → ``(B, 3, H, W)``; equal to ``forward`` of the
        window up to float rounding. A model with ``snow_cues`` also needs the ``window`` itself,
        ``(B, T, 3, H, W)``."""
        if len(feats) != self.config.frames:
            raise ValueError(f"the model takes {self.config.frames} frames, got {len(feats)}")
        H, W = centre.shape[-2:]
        if self.config.snow_cues:
            if window is None:
                raise ValueError("a model with snow_cues needs the window's frames")
            B, T, C = window.shape[:3]
            wp = self._pad(window.reshape(B, T * C, H, W))
            window = wp.reshape(B, T, C, *wp.shape[-2:])
        centre = self._pad(centre)
        return self._refine(self.frontend.fuse(feats, centre), centre, H, W, window=window)


def _init_linear(m: nn.Module) -> None:
    # as the public code: Linear weights truncated-normal (std .02), LayerNorms to identity
    if isinstance(m, nn.Linear):
        nn.init.trunc_normal_(m.weight, std=0.02)
        if m.bias is not None:
            nn.init.zeros_(m.bias)
    elif isinstance(m, nn.LayerNorm):
        nn.init.ones_(m.weight)
        nn.init.zeros_(m.bias)


def build_model(cfg: ModelConfig | dict | str, scan_backend: str = "auto") -> BVIMamba:
    """A model from a :class:`ModelConfig`, its dict, or a preset name."""
    from .presets import model_config

    if isinstance(cfg, str):
        cfg = model_config(cfg)
    elif isinstance(cfg, dict):
        cfg = ModelConfig.from_dict(cfg)
    return BVIMamba(cfg, scan_backend)


def count_parameters(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())
