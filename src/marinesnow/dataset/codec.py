"""Delivery-codec augmentation: a window of frames through H.264 and back, in memory.

ROV footage reaches a user as H.264 (or H.265) at a modest rate, and the codec does not leave
snow as the composition adds it: flakes a pixel or two wide lose their colour to the 4:2:0
chroma planes, and the quantiser smears their edges into the blocks around them and across the
frames that predict from them. A model trained only on pairs composed after decoding never sees
snow like that (measured at stop 42: on eval_heavy's lossless render the model gained inliers
and dense points over no enhancement; on the same render through H.264 it lost a little of
each). :func:`h264_roundtrip` gives a training item its input as a delivery would, and
:class:`marinesnow.dataset.pairs.PairDataset` passes the clean window through the same encoder
at the same settings for the target, so the target is "this delivery without the snow": where
there is no snow the two agree and the loss asks for the input unchanged.

The encoder is libx264 (PyAV's bundled FFmpeg) at the settings of the demo's delivery
(``marinesnow.clips.video.VideoWriter``: preset ``veryfast``, ``yuv420p``) on one thread and
without its assembly, which makes it deterministic: the same frames at the same CRF give the same
pixels on every call, so workers and reruns compose the same items.
"""

from __future__ import annotations

from fractions import Fraction

import av
import numpy as np


def h264_roundtrip(frames: np.ndarray, crf: int) -> np.ndarray:
    """``(T, h, w, 3)`` uint8 RGB frames encoded as one H.264 stream (``crf``, yuv420p) and
    decoded again: the same shape and dtype. The first frame is a keyframe, the rest are predicted
    from it and each other (P or B frames, as x264 decides), as frames within a delivery's GOP
    are. Odd sizes are padded by repeating the last row or column (4:2:0 needs even ones) and
    cropped back."""
    if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
        raise ValueError(f"frames must be (T, h, w, 3) uint8, got {frames.shape} {frames.dtype}")
    t, h, w = frames.shape[:3]
    ph, pw = h % 2, w % 2
    src = np.pad(frames, ((0, 0), (0, ph), (0, pw), (0, 0)), mode="edge") if ph or pw else frames
    enc = av.CodecContext.create("libx264", "w")
    enc.width, enc.height, enc.pix_fmt = w + pw, h + ph, "yuv420p"
    enc.time_base, enc.framerate = Fraction(1, 25), Fraction(25)  # x264's rate control reads the frame rate
    enc.thread_type, enc.thread_count = "AUTO", 1  # as VideoWriter sets them
    # with its assembly, x264 coded the same frames two or three ways in ten calls at 6 of 30 frame
    # sizes (5 frames of 64x64 among them; measured in one process, PyAV's bundled x264); without
    # it, one way at each of 18 sizes and window lengths, at 1.6x the time (11 vs 7 ms for 3x128x128)
    enc.options = {"crf": str(int(crf)), "preset": "veryfast", "x264-params": "asm=0"}
    # converted here and held until the flush, so that nothing the encoder reads is freed under it
    pictures = [av.VideoFrame.from_ndarray(np.ascontiguousarray(src[k]), format="rgb24").reformat(format="yuv420p")
                for k in range(t)]
    packets = []
    for k, picture in enumerate(pictures):
        picture.pts, picture.time_base = k, enc.time_base
        packets += enc.encode(picture)
    packets += enc.encode(None)
    dec = av.CodecContext.create("h264", "r")
    dec.thread_count = 1
    out = []
    for p in packets:
        out += [f.to_ndarray(format="rgb24") for f in dec.decode(p)]
    out += [f.to_ndarray(format="rgb24") for f in dec.decode(None)]
    if len(out) != t:
        raise RuntimeError(f"H.264 round trip gave {len(out)} frames for {t}")
    return np.stack(out)[:, :h, :w]
