"""The set that issue 14's out-of-domain bars are checked on (``tests/metrics/test_ood.py``) and
that the shipped weights' JSON quotes as ``test_ood`` (``pretrain --rescore`` and ``--ship`` write
it, :func:`bar_scores`): SUBVO frames 180–220, which no pre-training recipe trains on, as they are
and in every :data:`~marinesnow.metrics.ood.PALETTES` water, with the shipped masks
(``ood_snow.npz``) at each of :data:`BAR_STRENGTHS`, and the same frames without snow.

Both strengths, since a colour-biased restoration gains on heavy snow and harms light snow (a
2400-step run at +2.80 dB mean, +0.70 dB worst on full-strength snow was -1.50 dB on an item of
the quarter-strength set).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..dataset.store import load_image_folder
from .ood import (
    PALETTES,
    SNOW_FREE_CHANGED_MAX,
    model_enhancer,
    ood_items,
    repalette,
    score_change,
    score_items,
    snow_free_items,
    summarize,
    summarize_change,
)

BAR_FRAMES = (180, 220)
BAR_STRENGTHS = (1.0, 0.25)
#: where the SUBVO frames lie, from the repository's root (read in place, never copied)
SUBVO = Path("..") / "shared" / "data" / "subvo"


def bar_sources(subvo) -> dict[str, np.ndarray]:
    """The bars' sources: the held-out SUBVO frames of ``subvo`` (the data folder) at 640×360,
    as they are (``subvo``) and re-palettised (``subvo_<palette>``)."""
    held_out = load_image_folder(Path(subvo) / "images", *BAR_FRAMES, (640, 360))
    return {"subvo": held_out, **{f"subvo_{k}": repalette(held_out, p) for k, p in PALETTES.items()}}


def bar_rows(model, sources: dict, masks: np.ndarray) -> list[dict]:
    """:func:`score_items` of the bars' snowy items (two per source and strength, seed 3), each
    row with its ``strength``."""
    rows = []
    for strength in BAR_STRENGTHS:
        scaled = np.rint(masks * strength).astype(np.int16)
        items = ood_items(sources, scaled, per_source=2, frames=model.num_frames, seed=3)
        rows += [{**r, "strength": strength} for r in score_items(model_enhancer(model), items)]
    return rows


def bar_free_rows(model, sources: dict, border: int | None = None) -> list[dict]:
    """:func:`score_change` of the bars' snow-free items (two per source, seed 5)."""
    items = snow_free_items(sources, per_source=2, frames=model.num_frames, seed=5)
    return score_change(model_enhancer(model, border=border), items)


def bar_block(rows: list[dict], free: list[dict]) -> dict:
    """The weights JSON's ``test_ood``: per strength :func:`summarize` with the worst gain, and the
    snow-free :func:`summarize_change` with its worst item."""
    worst = max(free, key=lambda r: r["changed_off_snow"])
    block = {"bar_snow_free": SNOW_FREE_CHANGED_MAX, "border": "the enhancer's default (8 px, on to the model's multiple)",
             "snow_free": summarize_change(free),
             "snow_free_worst": {k: worst[k] for k in ("changed_off_snow", "colour_shift", "index", "psnr_off_snow",
                                                       "source")}}
    for s in BAR_STRENGTHS:
        mine = [r for r in rows if r["strength"] == s]
        block[f"strength_{s}"] = {**summarize(mine),
                                  "worst_gain": min(r["output_psnr"] - r["input_psnr"] for r in mine)}
    return block


def bar_scores(model, root) -> dict:
    """``{"test_ood": bar_block(...)}``: ``model`` on the bars' set from the SUBVO frames beside the
    repository ``root`` with the shipped masks (``ood_snow.npz``): what the weights JSON quotes and
    the report shows; {} when the frames are not there."""
    from ..models.weights import WEIGHTS_DIR  # noqa: PLC0415

    subvo = Path(root) / SUBVO
    if not (subvo / "images").is_dir():
        return {}
    sources = bar_sources(subvo)
    masks = np.load(WEIGHTS_DIR / "ood_snow.npz")["masks"]
    return {"test_ood": bar_block(bar_rows(model, sources, masks), bar_free_rows(model, sources))}
