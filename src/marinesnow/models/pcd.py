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

    def __init__(self, nf: int, groups: int, max_offset: float = 0.0):
        super().__init__()
        self.offset_conv1 = nn.ModuleList([nn.Conv2d(2 * nf, nf, 3, 1, 1) for _ in range(self.LEVELS)])
        self.offset_conv2 = nn.ModuleList([nn.Conv2d(nf if i == self.LEVELS - 1 else 2 * nf, nf, 3, 1, 1)
                                           for i in range(self.LEVELS)])
        self.offset_conv3 = nn.ModuleList([nn.Conv2d(nf, nf, 3, 1, 1) for _ in range(self.LEVELS - 1)])
        self.dcn = nn.ModuleList([ModulatedDeformConv2d(nf, nf, 3, 1, 1, deformable_groups=groups, max_offset=max_offset)
                                  for _ in range(self.LEVELS)])
        self.feat_conv = nn.ModuleList([nn.Conv2d(2 * nf, nf, 3, 1, 1) for _ in range(self.LEVELS - 1)])
        self.cas_offset_conv1 = nn.Conv2d(2 * nf, nf, 3, 1, 1)
        self.cas_offset_conv2 = nn.Conv2d(nf, nf, 3, 1, 1)
        self.cas_dcn = ModulatedDeformConv2d(nf, nf, 3, 1, 1, deformable_groups=groups, max_offset=max_offset)

    @staticmethod
    def _up(x: torch.Tensor) -> torch.Tensor:
        return F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)

    # The first offset conv of every level, and the cascading one, see (neighbour, reference)
    # concatenated; as a sum of a conv of each half, the neighbour's half is a property of the
    # frame alone (cacheable across the windows it is part of) and the reference's half is
    # computed once per window instead of once per frame.

    def neighbour_terms(self, nbr: list[torch.Tensor]) -> list[torch.Tensor]:
        """Per level: the neighbour half of ``offset_conv1`` (with its bias), ``(N, nf, h, w)``."""
        nf = nbr[0].shape[1]
        return [F.conv2d(f, c.weight[:, :nf], c.bias, padding=1) for f, c in zip(nbr, self.offset_conv1)]

    def reference_terms(self, ref: list[torch.Tensor]) -> list[torch.Tensor]:
        """Per level the reference half of ``offset_conv1``, then that of ``cas_offset_conv1``."""
        nf = ref[0].shape[1]
        terms = [F.conv2d(f, c.weight[:, nf:], padding=1) for f, c in zip(ref, self.offset_conv1)]
        return terms + [F.conv2d(ref[0], self.cas_offset_conv1.weight[:, nf:], padding=1)]

    @staticmethod
    def _plus_ref(a: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
        """``a`` ``(B·T, …)`` plus ``r`` ``(B, …)`` broadcast over the ``T`` frames of each item."""
        if a.shape[0] == r.shape[0]:
            return a + r
        B = r.shape[0]
        return (a.unflatten(0, (B, -1)) + r.unsqueeze(1)).flatten(0, 1)

    def forward(self, nbr: list[torch.Tensor], ref: list[torch.Tensor], nbr_terms: list[torch.Tensor] | None = None,
                ref_terms: list[torch.Tensor] | None = None) -> torch.Tensor:
        """Align ``nbr`` (per level ``(B·T, nf, h, w)``) to ``ref`` (per level ``(B, nf, h, w)``,
        the same for the ``T`` neighbours of an item) → ``(B·T, nf, H, W)``. The terms are
        :meth:`neighbour_terms` / :meth:`reference_terms`, computed here when not given."""
        nbr_terms = self.neighbour_terms(nbr) if nbr_terms is None else nbr_terms
        ref_terms = self.reference_terms(ref) if ref_terms is None else ref_terms
        nf = nbr[0].shape[1]
        up_offset = up_feat = None
        for i in range(self.LEVELS - 1, -1, -1):  # level index 0 = full resolution
            offset = _lrelu(self._plus_ref(nbr_terms[i], ref_terms[i]))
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
        cas = F.conv2d(feat, self.cas_offset_conv1.weight[:, :nf], self.cas_offset_conv1.bias, padding=1)
        offset = _lrelu(self.cas_offset_conv2(_lrelu(self._plus_ref(cas, ref_terms[-1]))))
        return _lrelu(self.cas_dcn(feat, offset))


class AlignmentFrontEnd(nn.Module):
    """``(B, T, 3, H, W)`` → ``(B, 3, H, W)``: align every frame to the centre one, fuse, reconstruct,
    add the centre frame. ``H`` and ``W`` must be multiples of 4 (two stride-2 pyramid levels).

    Runs channels-last (convolutions with few channels are two to three times faster so on the
    CPU). For video, :meth:`frame_features` of a frame can be computed once and reused by every
    window the frame is part of, then :meth:`fuse` gives a window's output from them.
    """

    def __init__(self, frames: int, in_ch: int = 3, nf: int = 16, groups: int = 8, extract_blocks: int = 5,
                 reconstruct_blocks: int = 10, max_offset: float = 0.0):
        super().__init__()
        self.frames, self.centre = frames, frames // 2
        self.pyramid = FeaturePyramid(in_ch, nf, extract_blocks)
        self.pcd = PCDAlignment(nf, groups, max_offset)
        self.fusion = nn.Conv2d(frames * nf, nf, 1)
        self.reconstruction = nn.Sequential(*[ResidualBlockNoBN(nf) for _ in range(reconstruct_blocks)])
        self.conv_last = nn.Conv2d(nf, in_ch, 3, 1, 1)

    def frame_features(self, frames: torch.Tensor) -> list[torch.Tensor]:
        """``(N, 3, H, W)`` → what alignment needs of each frame alone: the pyramid's three levels
        ``(N, nf, H / 2^l, W / 2^l)``, channels-last."""
        return self.pyramid(frames.contiguous(memory_format=torch.channels_last))

    def _reconstruct(self, aligned: list[torch.Tensor], centre: torch.Tensor) -> torch.Tensor:
        # fusion (a 1×1 conv of the T aligned features concatenated) as a sum over the frames
        nf = aligned[0].shape[1]
        w = self.fusion.weight
        fused = F.conv2d(aligned[0], w[:, :nf], self.fusion.bias)
        for t in range(1, len(aligned)):
            fused = fused + F.conv2d(aligned[t], w[:, t * nf:(t + 1) * nf])
        return self.conv_last(self.reconstruction(fused)) + centre

    def fuse(self, feats: list[list[torch.Tensor]], centre: torch.Tensor) -> torch.Tensor:
        """The output from the :meth:`frame_features` of a window's ``T`` frames (``feats[t]``,
        batch ``B`` each) and its centre frame ``(B, 3, H, W)``; frame by frame, so that only
        one frame's alignment temporaries are alive at a time."""
        ref = feats[self.centre]
        ref_terms = self.pcd.reference_terms(ref)
        aligned = [self.pcd(f, ref, ref_terms=ref_terms) for f in feats]
        return self._reconstruct(aligned, centre)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        B, T, C, H, W = x.shape
        feats = self.frame_features(x.reshape(B * T, C, H, W))
        # frame by frame (B at a time): on the CPU the smaller temporaries stay in cache, which
        # is faster than one batch of all B·T frames
        per_frame = [[f.unflatten(0, (B, T))[:, t] for f in feats] for t in range(T)]
        return self.fuse(per_frame, x[:, self.centre])
