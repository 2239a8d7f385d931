"""Classical marine-snow filters the learned model is compared with.

Each takes frames as ``(H, W, 3)`` uint8 RGB (or a ``(T, H, W, 3)`` window for the temporal
filter) and returns one ``(H, W, 3)`` uint8 frame. Borders replicate the edge pixel.
"""

from __future__ import annotations

import cv2
import numpy as np


def median_spatial(frame: np.ndarray, k: int = 3) -> np.ndarray:
    """k×k median per channel (k odd). OpenCV's medianBlur: exact for uint8, border replicate."""
    if k % 2 != 1 or k < 3:
        raise ValueError(f"median_spatial: k must be odd and >= 3, got {k}")
    return cv2.medianBlur(np.ascontiguousarray(frame), k)


def _window_stats(frame: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Min, median and max over k×k windows (border replicate), per channel."""
    kernel = np.ones((k, k), np.uint8)
    lo = cv2.erode(frame, kernel, borderType=cv2.BORDER_REPLICATE)
    hi = cv2.dilate(frame, kernel, borderType=cv2.BORDER_REPLICATE)
    return lo, cv2.medianBlur(frame, k), hi


def median_adaptive(frame: np.ndarray, max_k: int = 7) -> np.ndarray:
    """Adaptive median filter (Hwang & Haddad 1995), per channel.

    For each pixel the window grows from 3×3 to ``max_k``×``max_k`` until its median is not
    itself an extreme (min < med < max). The pixel is then kept if it is not an extreme of
    that window, else replaced by the median; where no window qualifies, the largest
    window's median is used. Unlike a plain median it leaves texture that is not impulsive
    (most of the seabed) untouched and removes small bright specks.
    """
    if max_k % 2 != 1 or max_k < 3:
        raise ValueError(f"median_adaptive: max_k must be odd and >= 3, got {max_k}")
    frame = np.ascontiguousarray(frame)
    out = np.empty_like(frame)
    done = np.zeros(frame.shape, bool)
    med = frame
    for k in range(3, max_k + 1, 2):
        lo, med, hi = _window_stats(frame, k)
        ok = (lo < med) & (med < hi) & ~done
        keep = (lo < frame) & (frame < hi)
        out[ok] = np.where(keep, frame, med)[ok]
        done |= ok
    out[~done] = med[~done]
    return out


def median_temporal(window: np.ndarray, k: int = 3) -> np.ndarray:
    """3-D spatio-temporal median over a ``(T, H, W, 3)`` window and k×k pixels, centre frame.

    After Cyganek & Gongola (2018): marine snow moves between frames while the scene barely
    does, so a median over a small space-time cube rejects it. T and k odd. The T·k·k values
    of each pixel are gathered from shifted views and reduced with ``np.partition`` (exact).
    """
    t, h, w, c = window.shape
    if t % 2 != 1 or k % 2 != 1:
        raise ValueError(f"median_temporal: window length and k must be odd, got T={t}, k={k}")
    r = k // 2
    padded = np.pad(window, ((0, 0), (r, r), (r, r), (0, 0)), mode="edge")
    # Row bands keep the (T·k·k, band, W, 3) stack small at 2048×1080.
    out = np.empty((h, w, c), np.uint8)
    band = max(1, (1 << 24) // max(1, t * k * k * w * c))
    n = t * k * k
    for y0 in range(0, h, band):
        y1 = min(h, y0 + band)
        stack = np.stack([padded[ti, y0 + dy:y1 + dy, dx:dx + w]
                          for ti in range(t) for dy in range(k) for dx in range(k)])
        out[y0:y1] = np.partition(stack, n // 2, axis=0)[n // 2]
    return out
