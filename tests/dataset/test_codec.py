"""The delivery-codec augmentation's H.264 round trip against a real delivered file (the pair
Dataset's codec items are tested in test_data.py)."""

from __future__ import annotations

import av
import numpy as np
import pytest

from marinesnow.clips.video import read_video
from marinesnow.dataset.codec import h264_roundtrip


def textured(t: int, h: int, w: int, seed: int = 0) -> np.ndarray:
    """A moving smooth texture with a few bright flakes: what the codec has to code."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:h, 0:w]
    base = np.stack([128 + 60 * np.sin(xx / 9 + c) * np.cos(yy / 13 + c) for c in range(3)], -1)
    out = np.stack([np.roll(base, 2 * k, axis=1) for k in range(t)]).astype(np.uint8)
    for k in range(t):
        for y, x in rng.integers(2, min(h, w) - 2, (6, 2)):
            out[k, y:y + 2, x:x + 2] = 250
    return out


def psnr(a: np.ndarray, b: np.ndarray) -> float:
    return float(10 * np.log10(255.0**2 / np.mean((a.astype(float) - b.astype(float)) ** 2)))


def deliver(path, frames: np.ndarray, crf: int) -> None:
    """The slow obvious way: an H.264 file through PyAV's container API, at the round trip's settings."""
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=25, options={"crf": str(crf), "preset": "veryfast", "x264-params": "asm=0"})
        s.width, s.height, s.pix_fmt = frames.shape[2], frames.shape[1], "yuv420p"
        s.codec_context.thread_count = 1
        for k, f in enumerate(frames):
            frame = av.VideoFrame.from_ndarray(f, format="rgb24")
            frame.pts = k
            for p in s.encode(frame):
                c.mux(p)
        for p in s.encode():
            c.mux(p)


@pytest.mark.parametrize("crf,shape", [(18, (5, 48, 64)), (23, (3, 128, 128)), (30, (5, 64, 64))])
def test_the_round_trip_is_what_a_delivered_h264_file_decodes_to(tmp_path, crf, shape):
    frames = textured(*shape)
    deliver(tmp_path / "d.mp4", frames, crf)
    delivered = read_video(tmp_path / "d.mp4")
    got = h264_roundtrip(frames, crf)
    assert got.shape == frames.shape and got.dtype == np.uint8
    assert np.array_equal(got, delivered)
    assert not np.array_equal(got, frames)  # it is lossy
    # and deterministic (5 frames of 64x64 is a size where x264's assembly is not)
    assert all(np.array_equal(h264_roundtrip(frames, crf), got) for _ in range(8))


def test_lower_crf_is_closer_and_odd_sizes_come_back_whole():
    frames = textured(3, 37, 51, seed=1)
    got = {crf: h264_roundtrip(frames, crf) for crf in (10, 23, 40)}
    assert all(g.shape == frames.shape for g in got.values())
    q = [psnr(got[c], frames) for c in (10, 23, 40)]
    assert q[0] > q[1] > q[2] > 20, q
    with pytest.raises(ValueError, match="uint8"):
        h264_roundtrip(frames.astype(np.int16), 23)
