"""Contact sheet: a clean and a snowy frame of each recording, side by side, labelled."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from ..outputs import atomic_output
from .presets import resolve_spec
from .render import Recording


def preview_frames(spec: dict, name: str, at: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """Clean and snowy RGB frames (uint8) of one recording at fraction ``at`` of its length."""
    full = resolve_spec(spec, f"simulate.recordings.{name}")
    rec = Recording(full)
    k = min(int(at * rec.n_frames), rec.n_frames - 1)
    fr = next(rec.frames(k, k + 1))
    return fr.clean, fr.snowy


def preview_run(spec: dict, name: str, n: int = 20, at: float = 0.5) -> list[np.ndarray]:
    """``n`` consecutive snowy RGB frames of one recording around fraction ``at`` of its length."""
    full = resolve_spec(spec, f"simulate.recordings.{name}")
    rec = Recording(full)
    k = max(0, min(int(at * rec.n_frames) - n // 2, rec.n_frames - n))
    return [fr.snowy for fr in rec.frames(k, k + n)]


def realism_preview(recordings: dict, real: list, out: str | Path, n: int = 20) -> Path:
    """The realism sheet (:func:`marinesnow.sim.realism.realism_sheet`): ``n`` frames of each
    recording (name -> spec) beside ``n`` of each real footage (folders of images or videos)."""
    from .realism import real_frames, realism_sheet

    rendered = {name: preview_run(spec, name, n) for name, spec in recordings.items()}
    # One frame width for all (the first recording's): the counts are per frame, so a
    # paper-size render beside a demo-size one would otherwise count ten times the pixels.
    width = next(iter(rendered.values()))[0].shape[1]
    rendered = {k: [_fit(f, width) for f in v] for k, v in rendered.items()}
    reals = {Path(p).name if Path(p).name != "images" else Path(p).parent.name: real_frames(p, n, width) for p in real}
    return realism_sheet(rendered, reals, out)


def _fit(img: np.ndarray, width: int) -> np.ndarray:
    if img.shape[1] == width:
        return img
    return cv2.resize(img, (width, int(round(img.shape[0] * width / img.shape[1]))), interpolation=cv2.INTER_AREA)


def contact_sheet(recordings: dict, out: str | Path, width: int = 560, at: float = 0.5) -> Path:
    """Write a PNG with one row per recording (name -> spec): clean | snowy, ``width`` px each."""
    rows = []
    for name, spec in recordings.items():
        clean, snowy = preview_frames(spec, name, at)
        full = resolve_spec(spec, f"simulate.recordings.{name}")
        h = int(round(clean.shape[0] * width / clean.shape[1]))
        pair = []
        for img, label in ((clean, "clean"), (snowy, "snowy")):
            small = cv2.resize(img, (width, h), interpolation=cv2.INTER_AREA)
            text = f"{name} ({full['preset']} {full['width']}x{full['height']}, {full['path']}) {label}"
            (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
            cv2.rectangle(small, (4, 4), (12 + tw, 10 + th + 4), (0, 0, 0), -1)
            cv2.putText(small, text, (8, 8 + th), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA)
            pair.append(small)
        rows.append(np.concatenate([pair[0], np.full((h, 4, 3), 255, np.uint8), pair[1]], 1))
    sheet = np.concatenate([np.concatenate([r, np.full((4, r.shape[1], 3), 255, np.uint8)], 0) for r in rows], 0)
    out = Path(out)
    with atomic_output(out) as tmp:  # the temporary name keeps the suffix, which picks the format
        if not cv2.imwrite(str(tmp), cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR)):
            raise OSError(f"{out}: could not write the image")
    return out
