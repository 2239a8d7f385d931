"""The training loss: the paper's plain L1, or ``harmless`` — L1 plus terms that make the model
do no harm (identity off the snow), keep texture (image gradients) and find the snow (alpha).

Every training pair is ``snowy = clip(clean + M_t)``, so the composed snow layer is exactly
``snowy_centre − clean`` (after clipping): the loss reads ``M_t`` from the pair itself and needs
nothing else from the dataset. A pixel is *snow* where ``|M_t|`` exceeds ``snow_threshold`` grey
levels in any channel (the masks carry a few levels of sensor noise elsewhere), dilated by
``dilate`` pixels to cover the flakes' soft edges.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from marinesnow.models.cues import dilate as square_dilation

KINDS = ("l1", "harmless")


def snow_region(centre: torch.Tensor, clean: torch.Tensor, threshold: float, dilate: int) -> torch.Tensor:
    """``(B, 3, H, W)`` snowy centre and clean frame in [-1, 1] → ``(B, 1, H, W)`` float {0, 1}:
    where the composed snow layer exceeds ``threshold`` grey levels (of 255), dilated."""
    levels = (centre - clean).abs().amax(dim=1, keepdim=True) * 127.5
    m = (levels > threshold).float()
    if dilate > 0:
        m = square_dilation(m, 2 * dilate + 1)
    return m


def image_gradients(x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Forward differences along x and y of ``(B, C, H, W)``."""
    return x[..., :, 1:] - x[..., :, :-1], x[..., 1:, :] - x[..., :-1, :]


def training_loss(pred: torch.Tensor, clean: torch.Tensor, centre: torch.Tensor, alpha_logit: torch.Tensor | None,
                  cfg: dict, restored: torch.Tensor | None = None) -> tuple[torch.Tensor, dict]:
    """The loss of a batch and its parts (floats, for the log).

    ``pred``, ``clean``, ``centre`` (the snowy centre input): ``(B, 3, H, W)`` in [-1, 1];
    ``alpha_logit``: the gated head's ``(B, 1, H, W)`` logits or None; ``cfg``: ``train.loss``.

    ``l1``: ``mean |pred − clean|``. ``harmless``: that, plus ``identity ·`` the mean of
    ``|pred − centre|`` over the pixels off the snow (the output must equal the input there),
    plus ``texture ·`` L1 between the image gradients of ``pred`` and ``clean``, plus ``alpha ·``
    binary cross-entropy of the predicted alpha against the snow region (gated head only; snow
    pixels weighted by ``alpha_pos_weight``: snow is a few per cent of a frame, and unweighted the
    alpha learns "never snow" first; ``alpha_threshold``, where given, is the alpha's own snow
    threshold: the region above 10 levels is mostly the masks' faint haze and sensor noise, median
    4–10 levels on the out-of-domain items, which no cue can tell from the scene, and an alpha
    taught it stays at its prior everywhere), plus ``restore ·`` L1 of ``restored`` (the gated head's
    restoration before the gate) against the clean frame on the snow region: through the gate
    alone the restoration gets gradient only where the gate is open, and a gate in front of a
    restoration that has not learned closes (measured: the identity by step 1200). With
    ``restore_on: both`` the mean over the rest of the frame is added (each region its own
    mean), so the restoration is the identity off the snow too and a gate that opens there by
    mistake changes little (on the snow alone, a 2400-step run's restoration was off by 1.7–3.8
    grey levels of colour everywhere else; one mean over the whole frame, where snow is a few
    per cent, taught the restoration nothing but the identity in 400 steps).
    """
    l1 = F.l1_loss(pred, clean)
    if cfg["kind"] == "l1":
        return l1, {"l1": float(l1.detach())}
    snow = snow_region(centre, clean, cfg["snow_threshold"], cfg["dilate"])
    off = 1.0 - snow
    # per sample, then the batch mean: so a batch split over DDP ranks gives the same loss
    per = ((pred - centre).abs() * off).sum(dim=(1, 2, 3)) / (off.sum(dim=(1, 2, 3)) * pred.shape[1]).clamp_min(1.0)
    identity = per.mean()
    (pgx, pgy), (cgx, cgy) = image_gradients(pred), image_gradients(clean)
    texture = 0.5 * (F.l1_loss(pgx, cgx) + F.l1_loss(pgy, cgy))
    loss = l1 + cfg["identity"] * identity + cfg["texture"] * texture
    parts = {"l1": float(l1.detach()), "identity": float(identity.detach()), "texture": float(texture.detach())}
    if alpha_logit is not None and cfg["alpha"] > 0:
        pos = torch.tensor(float(cfg["alpha_pos_weight"]), device=snow.device)
        target = snow
        if cfg.get("alpha_threshold") is not None:
            target = snow_region(centre, clean, cfg["alpha_threshold"], cfg["dilate"])
        bce = F.binary_cross_entropy_with_logits(alpha_logit.float(), target, pos_weight=pos)
        loss = loss + cfg["alpha"] * bce
        parts["alpha"] = float(bce.detach())
    if alpha_logit is not None and restored is not None and cfg.get("restore", 0) > 0:
        regions = [snow] if cfg.get("restore_on", "snow") == "snow" else [snow, off]
        restore = sum((((restored - clean).abs() * r).sum(dim=(1, 2, 3)) /
                       (r.sum(dim=(1, 2, 3)).clamp_min(1.0) * restored.shape[1])).mean() for r in regions)
        loss = loss + cfg["restore"] * restore
        parts["restore"] = float(restore.detach())
    return loss, parts
