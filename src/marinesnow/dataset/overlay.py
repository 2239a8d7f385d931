"""Burnt-in overlays as hard negatives for training.

ROV and survey video nearly always carries burnt-in text: a timecode whose frame digits change
every frame, a depth, a heading. It is bright, thin, sharp-edged and, in its last digits,
transient — every cue a snow gate looks for — and it is not snow. An item with an overlay
(``dataset.augment.snow.overlay``) has the same text burnt into its input frames and into its
target (the centre frame's text), so the loss asks the model to leave it exactly as it is.

The text is drawn with OpenCV's Hershey fonts (what overlay boxes of capture cards look like
closely enough: thin strokes, one or two lines, often with a dark outline), one random look per
item from its own random stream, so items stay reproducible.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

#: the colours overlays come in (RGB): white, yellow, green, cyan
COLOURS = ((255, 255, 255), (255, 240, 40), (60, 255, 60), (80, 230, 255))
FONTS = (cv2.FONT_HERSHEY_SIMPLEX, cv2.FONT_HERSHEY_PLAIN, cv2.FONT_HERSHEY_DUPLEX)
#: frames per second of the drawn timecode (its last two digits change every frame)
FPS = 25
_AROUND = tuple((dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if dx or dy)


@dataclass(frozen=True)
class Overlay:
    """One item's overlay: where and how its text is drawn, and the timecode at the centre frame."""

    font: int
    scale: float
    thickness: int
    colour: tuple[int, int, int]
    outline: bool
    origin: tuple[int, int]
    frame0: int
    second_line: str | None
    line_gap: int

    def lines(self, t: int) -> list[str]:
        """The text of the frame ``t`` frames after the centre's."""
        f = max(self.frame0 + t, 0)
        s, ff = divmod(f, FPS)
        m, s = divmod(s, 60)
        h, m = divmod(m, 60)
        code = f"{h % 24:02d}:{m:02d}:{s:02d}:{ff:02d}"
        return [code] if self.second_line is None else [code, self.second_line]


def overlay_spec(rng: np.random.Generator, w: int, h: int) -> Overlay:
    """A random overlay for a ``w × h`` crop: font, size, colour, outline, position (the
    timecode's last digits inside the crop) and a second line (depth and heading) in half the
    items."""
    scale = float(rng.uniform(0.22, 0.65))  # down to the few-pixel timestamps of 640-px-wide footage
    font = FONTS[int(rng.integers(len(FONTS)))]
    if font == cv2.FONT_HERSHEY_PLAIN:
        scale *= 1.6  # the plain font is drawn smaller at the same scale
    thickness = 1 if rng.random() < 0.7 else 2
    colour = COLOURS[int(rng.integers(len(COLOURS)))]
    second = f"D {rng.uniform(2, 300):6.1f}m  H {int(rng.integers(360)):03d}" if rng.random() < 0.5 else None
    (tw, th), _ = cv2.getTextSize("00:00:00:00", font, scale, thickness)
    # the right end (the frame digits, the part that changes) inside the crop; the rest may run off it
    x = int(rng.integers(min(tw, w) // 2, w + 1)) - tw
    y = int(rng.integers(th, max(h, th + 1) + 1))
    return Overlay(font=font, scale=scale, thickness=thickness, colour=colour, outline=bool(rng.random() < 0.5),
                   origin=(x, y), frame0=int(rng.integers(0, 24 * 3600 * FPS)), second_line=second,
                   line_gap=int(th * 1.6) + 2)


def burn(frame: np.ndarray, ov: Overlay, t: int = 0) -> np.ndarray:
    """Draw ``ov``'s text of frame ``t`` (frames after the centre) into ``frame`` (``(h, w, 3)``
    uint8, C-contiguous, written in place) and return it."""
    x, y = ov.origin
    for k, text in enumerate(ov.lines(t)):
        org = (x, y - k * ov.line_gap)  # a second line sits above the timecode
        if ov.outline:  # the text shifted by a pixel each way in black (a thicker stroke would widen
            for dx, dy in _AROUND:  # the glyphs' advance too, and the outline would not match the text)
                cv2.putText(frame, text, (org[0] + dx, org[1] + dy), ov.font, ov.scale, (0, 0, 0), ov.thickness,
                            cv2.LINE_AA)
        cv2.putText(frame, text, org, ov.font, ov.scale, ov.colour, ov.thickness, cv2.LINE_AA)
    return frame
