"""Enhancement: windows and their edges, classical filters vs direct references, videos, external."""

from __future__ import annotations

import sys
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
import scipy.ndimage as ndi
import torch

from marinesnow import baselines, enhance, video
from marinesnow.errors import UserError
from marinesnow.tiling import tile_starts, tiled_apply

rng = np.random.default_rng(7)


@pytest.mark.parametrize("n", [1, 2, 3, 5, 9])
def test_reflect_index_matches_numpy_reflect(n):
    ref = np.pad(np.arange(n), 6, mode="reflect") if n > 1 else np.zeros(13, int)
    assert [enhance.reflect_index(i, n) for i in range(-6, n + 6)] == list(ref)


@pytest.mark.parametrize("n,t", [(1, 3), (2, 5), (4, 5), (7, 3), (10, 5), (3, 1)])
def test_windows_are_centred_and_reflected_at_the_ends(n, t):
    frames = [np.full((2, 3, 3), i, np.uint8) for i in range(n)]
    got = list(enhance.windows(iter(frames), t))
    assert len(got) == n
    r = t // 2
    for i, win in enumerate(got):
        want = [enhance.reflect_index(i + d, n) for d in range(-r, r + 1)]
        assert list(win[:, 0, 0, 0]) == want


@pytest.mark.parametrize("k", [3, 5])
def test_median_spatial_equals_scipy(k):
    img = rng.integers(0, 256, (23, 31, 3), dtype=np.uint8)
    ref = ndi.median_filter(img, size=(k, k, 1), mode="nearest")
    assert np.array_equal(baselines.median_spatial(img, k), ref)


def _adaptive_reference(img: np.ndarray, max_k: int) -> np.ndarray:
    """Hwang & Haddad's adaptive median, pixel by pixel."""
    h, w, c = img.shape
    out = img.copy()
    for ch in range(c):
        for y in range(h):
            for x in range(w):
                z = int(img[y, x, ch])
                for k in range(3, max_k + 1, 2):
                    r = k // 2
                    win = np.array([img[min(max(y + dy, 0), h - 1), min(max(x + dx, 0), w - 1), ch]
                                    for dy in range(-r, r + 1) for dx in range(-r, r + 1)], int)
                    lo, med, hi = win.min(), int(np.median(win)), win.max()
                    if lo < med < hi:
                        out[y, x, ch] = z if lo < z < hi else med
                        break
                else:
                    out[y, x, ch] = med
    return out


def test_median_adaptive_equals_pixel_loop_reference():
    img = rng.integers(0, 256, (13, 11, 3), dtype=np.uint8)
    img[3:5, 4:6] = 255  # a speck
    img[8:, :4] = 90     # a flat patch: medians equal min and max there
    assert np.array_equal(baselines.median_adaptive(img, 7), _adaptive_reference(img, 7))


@pytest.mark.parametrize("t,k", [(3, 3), (5, 3), (3, 5)])
def test_median_temporal_equals_scipy(t, k):
    win = rng.integers(0, 256, (t, 17, 21, 3), dtype=np.uint8)
    ref = ndi.median_filter(win, size=(t, k, k, 1), mode="nearest")[t // 2]
    assert np.array_equal(baselines.median_temporal(win, k), ref)


@pytest.fixture
def clip(tmp_path) -> Path:
    frames = rng.integers(0, 256, (7, 30, 42, 3), dtype=np.uint8)
    path = tmp_path / "in.mkv"
    video.write_video(path, frames, Fraction(25, 2))
    return path


@pytest.mark.parametrize("name,spec", [("none", {}), ("median_spatial", {"k": 5}),
                                       ("median_adaptive", {"max_k": 5}),
                                       ("median_temporal", {"k": 3, "frames": 5})])
def test_enhance_video_preserves_frames_size_fps(clip, tmp_path, name, spec):
    method = enhance.make_method(name, spec)
    out = tmp_path / "out" / f"{name}.mkv"
    stats = enhance.enhance_video(clip, out, method, preview=tmp_path / "out" / "p.mp4",
                                  stills_dir=tmp_path / "out" / "stills", stills=3, progress=False)
    src, got = video.read_video(clip), video.read_video(out)
    info = video.probe(out)
    assert got.shape == src.shape and info.fps == Fraction(25, 2) and stats["frames"] == 7
    assert sorted(p.name for p in (tmp_path / "out" / "stills").iterdir()) == \
        ["frame_000000.png", "frame_000003.png", "frame_000006.png"]
    for i in range(len(src)):
        win = np.stack([src[enhance.reflect_index(i + d, 7)] for d in range(-(method.window // 2), method.window // 2 + 1)])
        assert np.array_equal(got[i], method(win)), f"frame {i}"
    if name == "none":
        assert np.array_equal(got, src)


def test_external_copy_and_failure(clip, tmp_path):
    out = tmp_path / "ext" / "copy.mkv"
    enhance.run_external("cp {input} {output}", clip, out)
    assert np.array_equal(video.read_video(out), video.read_video(clip))
    bad = tmp_path / "ext" / "bad.mkv"
    with pytest.raises(UserError, match=r"exited with status 3: boom") as err:
        enhance.run_external("echo boom >&2; exit 3 # {input} {output}", clip, bad, name="bem")
    assert "method bem" in str(err.value)
    short = tmp_path / "ext" / "short.mkv"
    script = tmp_path / "two_frames.py"
    script.write_text("import sys, numpy as np\nfrom marinesnow.video import write_video\n"
                      "write_video(sys.argv[1], np.zeros((2, 30, 42, 3), np.uint8), 12.5)\n")
    with pytest.raises(UserError, match="output has 2 frames 42x30, input 7 frames 42x30"):
        enhance.run_external(f"{sys.executable} {script} {{output}} # {{input}}", clip, short)
    assert sorted(p.name for p in (tmp_path / "ext").iterdir()) == ["copy.mkv"]


def test_corrupt_input_gives_clear_error_and_no_output(clip, tmp_path):
    data = bytearray(clip.read_bytes())
    data[len(data) // 2: len(data) // 2 + 500] = bytes(500)
    bad = tmp_path / "bad.mkv"
    bad.write_bytes(bytes(data))
    out_dir = tmp_path / "o"
    with pytest.raises(UserError, match=r"bad\.mkv: .*(corrupt|ended)"):
        enhance.enhance_video(bad, out_dir / "x.mkv", enhance.make_method("median_spatial", {}),
                              preview=out_dir / "x.mp4", progress=False)
    assert not out_dir.exists() or list(out_dir.iterdir()) == []


def test_unknown_method_kind():
    with pytest.raises(UserError, match=r"enhance.methods.foo: unknown kind 'foo'"):
        enhance.make_method("foo", {})


@pytest.mark.parametrize("size,tile,overlap", [(100, 40, 8), (40, 40, 8), (97, 32, 12), (20, 64, 8)])
def test_tile_starts_cover_with_overlap(size, tile, overlap):
    starts = tile_starts(size, tile, overlap)
    t = min(tile, size)
    assert starts[0] == 0 and starts[-1] + t == size
    assert all(b - a <= t - overlap for a, b in zip(starts, starts[1:]))


def test_tiled_equals_untiled_for_a_local_model():
    torch.manual_seed(0)
    # Receptive field 7x7 (radius 3) < overlap / 2, so every blended pixel sees its full context.
    net = torch.nn.Sequential(torch.nn.Conv2d(9, 8, 3, padding=1), torch.nn.GELU(),
                              torch.nn.Conv2d(8, 8, 3, padding=1), torch.nn.GELU(),
                              torch.nn.Conv2d(8, 3, 3, padding=1))

    def fn(x):  # (B, T, 3, h, w) -> (B, 3, h, w)
        return net(x.flatten(1, 2))

    frames = torch.rand(3, 3, 150, 170) * 2 - 1
    with torch.no_grad():
        full = fn(frames[None])[0]
        tiled = tiled_apply(fn, frames, tile=64, overlap=16, batch=3)
    # The receptive field (radius 3) is within a quarter of the overlap: exact, no seams.
    assert (tiled - full).abs().max().item() < 1e-4
    # Without the margin (overlap 4: quarter 1 < radius 3) the seams show: the test can fail.
    with torch.no_grad():
        seamy = tiled_apply(fn, frames, tile=64, overlap=4, batch=3)
    assert (seamy - full).abs().max().item() > 1e-3
