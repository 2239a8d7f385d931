"""The out-of-domain check: scenes the model never trained on, with composited snow, scored
against their clean versions — and the change the model makes off the snow.

Sources (each ``(N, H, W, 3)`` uint8, consecutive frames): held-out real SUBVO frames, and
held-out renders re-palettised to other waters (:data:`PALETTES`). Each item is a window of
``frames`` consecutive clean frames cropped to a snow mask's size, composed as the paper does
(``clip(clean + M_t)``), with the exact snow region (``|M_t| > threshold`` levels).

The same sources without snow (:func:`snow_free_items`: whole frames, input = clean) ask the
do-no-harm question directly: anything a model changes there is a change of the scene.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..dataset.compose import add_snow
from .harm import change_outside_snow

#: fixed re-palettisations of a render, ``(gain RGB, gamma, offset RGB)``: other waters than the demo's
PALETTES = {
    "blue_water": ((0.55, 0.85, 1.25), 1.0, (0, 8, 20)),
    "green_coastal": ((0.75, 1.2, 0.7), 0.85, (4, 10, 0)),
    "warm_reef": ((1.35, 1.0, 0.75), 0.9, (12, 4, 0)),
    "bright_shallow": ((1.3, 1.35, 1.3), 0.7, (10, 10, 10)),
}


def repalette(frames: np.ndarray, palette: tuple) -> np.ndarray:
    """``(…, 3)`` uint8 → the same frames in another palette (``255 · gain · (v/255)^gamma + offset``)."""
    gain, gamma, offset = (np.asarray(v, np.float64) for v in palette)
    v = (np.arange(256) / 255.0)[:, None] ** gamma
    lut = np.clip(np.rint(255.0 * v * gain + offset), 0, 255).astype(np.uint8)  # (256, 3)
    return np.stack([lut[frames[..., c], c] for c in range(3)], axis=-1)


@dataclass
class OodItem:
    """One scored window: ``snowy`` ``(T, h, w, 3)`` uint8, ``clean`` ``(h, w, 3)`` (the centre's),
    ``snow`` ``(h, w)`` bool (the composed snow layer exceeds the threshold)."""

    source: str
    index: int
    snowy: np.ndarray
    clean: np.ndarray
    snow: np.ndarray


def ood_items(sources: dict[str, np.ndarray], masks: np.ndarray, *, per_source: int = 4, frames: int = 5,
              threshold: float = 10.0, seed: int = 0) -> list[OodItem]:
    """``per_source`` windows of each source, each under a different stretch of snow.

    ``masks``: ``(P, N, h, w, 3)`` int16 snow mask sequences (patches); the windows' starts,
    crop offsets, patch and mask start are drawn from ``seed``.
    """
    rng = np.random.default_rng(seed)
    P, N, h, w, _ = masks.shape
    items = []
    for name, clip in sources.items():
        n, H, W, _ = clip.shape
        for k in range(per_source):
            j0 = int(rng.integers(max(n - frames, 0) + 1))
            y, x = int(rng.integers(H - h + 1)), int(rng.integers(W - w + 1))
            p, m0 = int(rng.integers(P)), int(rng.integers(N - frames + 1))
            js = np.clip(np.arange(j0, j0 + frames), 0, n - 1)
            clean = clip[js, y:y + h, x:x + w]
            snowy = np.stack([add_snow(np.ascontiguousarray(c), np.ascontiguousarray(masks[p, m0 + t]))
                              for t, c in enumerate(clean)])
            c = frames // 2
            layer = snowy[c].astype(np.int16) - clean[c]
            items.append(OodItem(name, k, snowy, np.ascontiguousarray(clean[c]), np.abs(layer).max(-1) > threshold))
    return items


#: the largest share of a snow-free frame that shipped weights may change by more than
#: ``CHANGE_LEVELS`` (about 20 pixels of a 640×360 frame; tests/metrics/test_ood.py asserts it).
#: Measured: the recipe's best candidate (config/pretrain.yaml) changes 0.04-0.49 % — it darkens
#: the bright rim of a pole, a burnt-in timestamp and tile grout — so it is not shipped.
SNOW_FREE_CHANGED_MAX = 1e-4


def snow_free_items(sources: dict[str, np.ndarray], *, per_source: int = 2, frames: int = 5,
                    seed: int = 0) -> list[OodItem]:
    """``per_source`` windows of whole frames of each source with no snow added: ``snowy`` is the
    clean window itself and the snow region is empty, so :func:`score_change` counts every change
    (``changed_off_snow``: the share of the frame changed by more than ``CHANGE_LEVELS``). The
    windows' starts are spread over the source (evenly, jittered from ``seed``)."""
    rng = np.random.default_rng(seed)
    items = []
    for name, clip in sources.items():
        n = len(clip)
        span = max(n - frames, 0) + 1
        for k in range(per_source):
            lo, hi = k * span // per_source, max((k + 1) * span // per_source, k * span // per_source + 1)
            j0 = int(rng.integers(lo, hi))
            js = np.clip(np.arange(j0, j0 + frames), 0, n - 1)
            window = np.ascontiguousarray(clip[js])
            items.append(OodItem(name, k, window, window[frames // 2], np.zeros(window.shape[1:3], bool)))
    return items


def score_items(enhance, items: list[OodItem]) -> list[dict]:
    """Per item: PSNR/SSIM of the snowy input and of ``enhance(snowy)`` (``(T, h, w, 3)`` →
    ``(h, w, 3)`` uint8) against clean, and the output's change outside snow."""
    from .groundtruth import psnr, ssim  # noqa: PLC0415

    rows = []
    for it in items:
        out = enhance(it.snowy)
        inp = it.snowy[len(it.snowy) // 2]
        rows.append({"source": it.source, "index": it.index, "snow_fraction": float(it.snow.mean()),
                     "input_psnr": psnr(inp, it.clean), "output_psnr": psnr(out, it.clean),
                     "input_ssim": ssim(inp, it.clean), "output_ssim": ssim(out, it.clean),
                     **change_outside_snow(out, inp, it.snow)})
    return rows


def score_change(enhance, items: list[OodItem]) -> list[dict]:
    """Per item: only the output's change outside snow against its input (what snow-free items
    measure; their PSNR against clean is the same figure)."""
    rows = []
    for it in items:
        inp = it.snowy[len(it.snowy) // 2]
        rows.append({"source": it.source, "index": it.index, **change_outside_snow(enhance(it.snowy), inp, it.snow)})
    return rows


def summarize(rows: list[dict]) -> dict:
    """The Done-when figures: mean gain, worst gain, mean and worst colour shift, and the mean and
    largest share of off-snow pixels changed by more than ``CHANGE_LEVELS``."""
    gain = np.array([r["output_psnr"] - r["input_psnr"] for r in rows])
    shift = np.array([r["colour_shift"] for r in rows])
    changed = np.array([r["changed_off_snow"] for r in rows])
    return {"items": len(rows), "mean_psnr_gain_db": float(gain.mean()), "min_psnr_gain_db": float(gain.min()),
            "mean_ssim_gain": float(np.mean([r["output_ssim"] - r["input_ssim"] for r in rows])),
            "mean_colour_shift": float(shift.mean()), "max_colour_shift": float(shift.max()),
            "mean_psnr_off_snow": float(np.mean([r["psnr_off_snow"] for r in rows])),
            "mean_changed_off_snow": float(changed.mean()), "max_changed_off_snow": float(changed.max())}


def summarize_change(rows: list[dict]) -> dict:
    """The do-no-harm figures of snow-free items (no PSNR gain there: input = clean): the
    output's PSNR against its input (mean and worst, capped at 100 dB), the worst colour shift
    and the mean and largest share of pixels changed by more than ``CHANGE_LEVELS``."""
    ps = np.array([r["psnr_off_snow"] for r in rows])
    changed = np.array([r["changed_off_snow"] for r in rows])
    return {"items": len(rows), "mean_psnr_vs_input": float(ps.mean()), "min_psnr_vs_input": float(ps.min()),
            "max_colour_shift": float(max(r["colour_shift"] for r in rows)),
            "mean_changed": float(changed.mean()), "max_changed": float(changed.max())}


def oracle_gains(items: list[OodItem], thresholds=(10, 20, 30, 60)) -> list[dict]:
    """The ceiling of snow removal, per item: the PSNR gain (dB) of an oracle that restores
    exactly the pixels whose composed snow layer exceeds each threshold (grey levels, the most
    over the channels) and leaves the rest as they are, and the share of the input's squared
    error that lies in pixels at most 10 levels off (the masks' faint haze and sensor noise,
    which no detector can tell from the scene)."""
    from .groundtruth import psnr  # noqa: PLC0415

    rows = []
    for it in items:
        inp = it.snowy[len(it.snowy) // 2]
        diff = inp.astype(np.float64) - it.clean
        layer = np.abs(diff).max(axis=-1)
        row = {"source": it.source, "index": it.index}
        for t in thresholds:
            out = np.where((layer > t)[..., None], it.clean, inp)
            row[f"gain_over_{t}"] = psnr(out, it.clean) - psnr(inp, it.clean)
        se = (diff ** 2).sum(axis=-1)
        row["error_share_at_most_10"] = float(se[layer <= 10].sum() / max(se.sum(), 1e-12))
        rows.append(row)
    return rows


def model_enhancer(model, device: str = "cpu", border: int | None = None):
    """``(T, h, w, 3)`` uint8 → ``(h, w, 3)`` uint8 with a BVI-Mamba (untiled; the items are small),
    each frame mirrored ``border`` pixels out first (up to the model's multiple) as the ``model`` method does
    (:func:`marinesnow.enhance.tiling.reflect_border`; default: the schema's)."""
    import torch  # noqa: PLC0415

    from .. import config as msconfig  # noqa: PLC0415
    from ..enhance.tiling import crop_border, reflect_border  # noqa: PLC0415

    if border is None:
        border = msconfig.schema()["$defs"]["methods"]["model"]["properties"]["border"]["default"]

    @torch.no_grad()
    def run(frames: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(np.ascontiguousarray(frames)).permute(0, 3, 1, 2).float().div(127.5).sub(1)
        x, box = reflect_border(x, border, model.config.multiple)
        y = crop_border(model(x.unsqueeze(0).to(device))[0], box)
        return ((y.clamp(-1, 1) + 1) * 127.5).round().byte().permute(1, 2, 0).cpu().numpy()

    return run
