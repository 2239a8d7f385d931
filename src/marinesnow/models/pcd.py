"""The alignment front end (EDVR): per-frame feature pyramid, PCD alignment of every frame to
the centre frame, fusion, reconstruction, and the centre frame added back."""

from __future__ import annotations

import torch
import torch.nn as nn
import torch.nn.functional as F

from .deform import ModulatedDeformConv2d


def _lrelu(x: torch.Tensor) -> torch.Tensor:
    return F.leaky_relu(x, 0.1)


class ResidualBlockNoBN(nn.Module):
    """``x + conv(ReLU(conv(x)))``, convs initialised small (×0.1) so a deep stack starts near identity."""

    def __init__(self, nf: int):
        super().__init__()
        self.conv1 = nn.Conv2d(nf, nf, 3, 1, 1)
        self.conv2 = nn.Conv2d(nf, nf, 3, 1, 1)
        for c in (self.conv1, self.conv2):
            nn.init.kaiming_normal_(c.weight)
            c.weight.data.mul_(0.1)
            nn.init.zeros_(c.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.conv2(F.relu(self.conv1(x)))


class FeaturePyramid(nn.Module):
    """``(N, 3, H, W)`` → features at full, ½ and ¼ resolution (``nf`` channels each)."""

    def __init__(self, in_ch: int, nf: int, blocks: int):
        super().__init__()
        self.conv_first = nn.Conv2d(in_ch, nf, 3, 1, 1)
        self.extract = nn.Sequential(*[ResidualBlockNoBN(nf) for _ in range(blocks)])
        self.l2 = nn.ModuleList([nn.Conv2d(nf, nf, 3, 2, 1), nn.Conv2d(nf, nf, 3, 1, 1)])
        self.l3 = nn.ModuleList([nn.Conv2d(nf, nf, 3, 2, 1), nn.Conv2d(nf, nf, 3, 1, 1)])

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        f1 = self.extract(_lrelu(self.conv_first(x)))
        f2 = _lrelu(self.l2[1](_lrelu(self.l2[0](f1))))
        f3 = _lrelu(self.l3[1](_lrelu(self.l3[0](f2))))
        return [f1, f2, f3]


class PCDAlignment(nn.Module):
    """Pyramid, cascading and deformable alignment of neighbour features to reference features.

    Coarse to fine: at each level the offsets are predicted from (neighbour, reference) and the
    up-sampled offsets of the level below (doubled with the resolution), a DCNv2 aligns the
    neighbour, and the result is fused with the up-sampled aligned features of the level below;
    a last cascading DCNv2 at full resolution refines it.
    """

    LEVELS = 3

    def __init__(self, nf: int, groups: int):
        super().__init__()
        self.offset_conv1 = nn.ModuleList([nn.Conv2d(2 * nf, nf, 3, 1, 1) for _ in range(self.LEVELS)])
        self.offset_conv2 = nn.ModuleList([nn.Conv2d(nf if i == self.LEVELS - 1 else 2 * nf, nf, 3, 1, 1)
                                           for i in range(self.LEVELS)])
        self.offset_conv3 = nn.ModuleList([nn.Conv2d(nf, nf, 3, 1, 1) for _ in range(self.LEVELS - 1)])
        self.dcn = nn.ModuleList([ModulatedDeformConv2d(nf, nf, 3, 1, 1, deformable_groups=groups)
                                  for _ in range(self.LEVELS)])
        self.feat_conv = nn.ModuleList([nn.Conv2d(2 * nf, nf, 3, 1, 1) for _ in range(self.LEVELS - 1)])
        self.cas_offset_conv1 = nn.Conv2d(2 * nf, nf, 3, 1, 1)
        self.cas_offset_conv2 = nn.Conv2d(nf, nf, 3, 1, 1)
        self.cas_dcn = ModulatedDeformConv2d(nf, nf, 3, 1, 1, deformable_groups=groups)

    @staticmethod
    def _up(x: torch.Tensor) -> torch.Tensor:
        return F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)

    def forward(self, nbr: list[torch.Tensor], ref: list[torch.Tensor]) -> torch.Tensor:
        up_offset = up_feat = None
        for i in range(self.LEVELS - 1, -1, -1):  # level index 0 = full resolution
            offset = _lrelu(self.offset_conv1[i](torch.cat([nbr[i], ref[i]], dim=1)))
            if i == self.LEVELS - 1:
                offset = _lrelu(self.offset_conv2[i](offset))
            else:
                offset = _lrelu(self.offset_conv2[i](torch.cat([offset, up_offset], dim=1)))
                offset = _lrelu(self.offset_conv3[i](offset))
            feat = self.dcn[i](nbr[i], offset)
            if i < self.LEVELS - 1:
                feat = self.feat_conv[i](torch.cat([feat, up_feat], dim=1))
            if i > 0:
                feat = _lrelu(feat)
                up_offset, up_feat = self._up(offset) * 2, self._up(feat)
        offset = _lrelu(self.cas_offset_conv2(_lrelu(self.cas_offset_conv1(torch.cat([feat, ref[0]], dim=1)))))
        return _lrelu(self.cas_dcn(feat, offset))


class AlignmentFrontEnd(nn.Module):
    """``(B, T, 3, H, W)`` → ``(B, 3, H, W)``: align every frame to the centre one, fuse, reconstruct,
    add the centre frame. ``H`` and ``W`` must be multiples of 4 (two stride-2 pyramid levels)."""

    def __init__(self, frames: int, in_ch: int = 3, nf: int = 16, groups: int = 8, extract_blocks: int = 5,
                 reconstruct_blocks: int = 10):
        super().__init__()
        self.frames, self.centre = frames, frames // 2
        self.pyramid = FeaturePyramid(in_ch, nf, extract_blocks)
        self.pcd = PCDAlignment(nf, groups)
        self.fusion = nn.Conv2d(frames * nf, nf, 1)
        self.reconstruction = nn.Sequential(*[ResidualBlockNoBN(nf) for _ in range(reconstruct_blocks)])
        self.conv_last = nn.Conv2d(nf, in_ch, 3, 1, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        B, T, C, H, W = x.shape
        feats = self.pyramid(x.reshape(B * T, C, H, W))
        feats = [f.reshape(B, T, *f.shape[1:]) for f in feats]
        ref = [f[:, self.centre] for f in feats]
        # all T frames in one batch: (B·T, …) against the reference repeated T times
        nbr = [f.reshape(B * T, *f.shape[2:]) for f in feats]
        ref_t = [r.unsqueeze(1).expand(-1, T, -1, -1, -1).reshape(B * T, *r.shape[1:]) for r in ref]
        aligned = self.pcd(nbr, ref_t).reshape(B, T * nbr[0].shape[1], H, W)
        out = self.conv_last(self.reconstruction(self.fusion(aligned)))
        return out + x[:, self.centre]
