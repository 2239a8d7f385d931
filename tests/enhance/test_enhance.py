"""Enhancement: windows and their edges, classical filters vs direct references, videos, external."""

from __future__ import annotations

import sys
from fractions import Fraction

import numpy as np
import pytest
import scipy.ndimage as ndi
import torch

from marinesnow.clips import video
from marinesnow.enhance import baselines, registry
from marinesnow.enhance import method as em
from marinesnow.enhance import sequence as enhance
from marinesnow.enhance.tiling import crop_border, reflect_border, tile_boxes, tile_starts, tiled_apply
from marinesnow.errors import UserError

rng = np.random.default_rng(7)


@pytest.mark.parametrize("n", [1, 2, 3, 5, 9])
def test_reflect_index_matches_numpy_reflect(n):
    ref = np.pad(np.arange(n), 6, mode="reflect") if n > 1 else np.zeros(13, int)
    assert [em.reflect_index(i, n) for i in range(-6, n + 6)] == list(ref)


@pytest.mark.parametrize("n,t", [(1, 3), (2, 5), (4, 5), (7, 3), (10, 5), (3, 1)])
def test_windows_are_centred_and_reflected_at_the_ends(n, t):
    frames = [np.full((2, 3, 3), i, np.uint8) for i in range(n)]
    got = list(em.windows(iter(frames), t))
    assert len(got) == n
    r = t // 2
    for i, win in enumerate(got):
        want = [em.reflect_index(i + d, n) for d in range(-r, r + 1)]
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


@pytest.mark.parametrize("name,spec", [("none", {}), ("median_spatial", {"k": 5}),
                                       ("median_adaptive", {"max_k": 5}),
                                       ("median_temporal", {"k": 3, "frames": 5})])
def test_enhance_video_preserves_frames_size_fps(clip, tmp_path, name, spec):
    method = registry.make_method(name, spec)
    out = tmp_path / "out" / f"{name}.mkv"
    stats = enhance.enhance_video(clip, out, method, preview=tmp_path / "out" / "p.mp4",
                                  stills_dir=tmp_path / "out" / "stills", stills=3, progress=False)
    src, got = video.read_video(clip), video.read_video(out)
    info = video.probe(out)
    assert got.shape == src.shape and info.fps == Fraction(25, 2) and stats["frames"] == 7
    assert sorted(p.name for p in (tmp_path / "out" / "stills").iterdir()) == \
        ["frame_000000.png", "frame_000003.png", "frame_000006.png"]
    for i in range(len(src)):
        win = np.stack([src[em.reflect_index(i + d, 7)] for d in range(-(method.window // 2), method.window // 2 + 1)])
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
    script.write_text("import sys, numpy as np\nfrom marinesnow.clips.video import write_video\n"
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
        enhance.enhance_video(bad, out_dir / "x.mkv", registry.make_method("median_spatial", {}),
                              preview=out_dir / "x.mp4", progress=False)
    assert not out_dir.exists() or list(out_dir.iterdir()) == []


def test_unknown_method_kind():
    with pytest.raises(UserError, match=r"enhance.methods.foo.kind: unknown method kind 'foo' \(known: none, "):
        registry.make_method("foo", {})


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


# ----------------------------------------------------------------------------- the model, tiled

def _tiny(seed=0, **over):
    from marinesnow.models.bvimamba import build_model
    from marinesnow.models.presets import model_config

    torch.manual_seed(seed)
    model = build_model(model_config("tiny", over)).eval()
    with torch.no_grad():  # non-zero offsets and U-Net output: every branch matters
        for m in model.modules():
            if hasattr(m, "conv_offset"):
                m.conv_offset.weight.normal_(0, 0.05)
                m.conv_offset.bias.normal_(0, 0.5)
        model.unet.conv_out.weight.normal_(0, 0.05)
    return model


@pytest.mark.parametrize("cues,border", [(False, 0), (True, 0), (True, 6)])
def test_streaming_features_equal_window_by_window_and_are_computed_once(cues, border):
    from marinesnow.enhance.model import StreamingTiledModel

    model = _tiny(depths=[1, 1], heads=[2, 2], snow_cues=cues)
    if cues:  # an open, cue-driven gate, so that the cues' tiles matter
        with torch.no_grad():
            model.alpha_head[0].weight.normal_(0, 0.3)
            model.alpha_head[-1].bias.zero_()
    frames = [rng.integers(0, 256, (40, 72, 3), dtype=np.uint8) for _ in range(6)]
    if cues:  # dim noise with bright flakes, a different place each frame: a non-zero temporal cue
        frames = [f // 4 for f in frames]
        for f in frames:
            for y, x in rng.integers(0, (38, 70), (12, 2)):
                f[y:y + 2, x:x + 2] = 250
    stream = StreamingTiledModel(model, tile=32, overlap=8, batch=2, border=border)  # 2x3 tiles (2x4 with the border)
    with torch.inference_mode():
        for idx, win in em.windows(iter(frames), 5, indices=True):
            x = torch.from_numpy(win).permute(0, 3, 1, 2).float() / 127.5 - 1.0
            got = stream(x, idx)
            want = tiled_apply(model, x, 32, 8, 2, border=border, multiple=model.config.multiple)
            assert got.shape == x.shape[1:] and (got - want).abs().max().item() < 1e-5
            assert set(stream.cache) == set(idx)  # frames that left the window are gone
    padded = reflect_border(torch.zeros(40, 72), border, model.config.multiple)[0].shape
    batches = -(-len(tile_boxes(*padded, 32, 8)[0]) // 2)
    assert batches == (3 if border == 0 else 4)
    assert stream.computed == 6 * batches  # each frame's features once per tile batch
    # another video through the same stream: its frames are not mistaken for the cached ones
    other = [f[::-1].copy() for f in frames[:2]]
    with torch.inference_mode():
        for idx, win in em.windows(iter(other), 5, indices=True):
            x = torch.from_numpy(win).permute(0, 3, 1, 2).float() / 127.5 - 1.0
            want = tiled_apply(model, x, 32, 8, 2, border=border, multiple=model.config.multiple)
            assert (stream(x, idx) - want).abs().max().item() < 1e-5


@pytest.mark.parametrize("shape,border,multiple", [((2, 3, 9, 13), 4, 1), ((3, 5, 6), 2, 1), ((1, 3, 4, 30), 9, 1),
                                                   ((3, 8, 8), 0, 8), ((2, 3, 37, 50), 3, 8), ((3, 40, 64), 8, 16)])
def test_reflect_border_is_numpys_reflect_to_the_multiple_and_crops_back(shape, border, multiple):
    x = torch.rand(shape)
    got, (top, left, h, w) = reflect_border(x, border, multiple)
    assert (h, w) == shape[-2:]
    pads = []
    for n, lo, size in ((h, top, got.shape[-2]), (w, left, got.shape[-1])):
        hi = size - n - lo
        if border == 0:
            assert lo == hi == 0
            continue
        # at least the border, up to the multiple, split evenly; a reflection reaches size - 1
        want = -(-(n + 2 * border) // multiple) * multiple - n
        assert (lo, hi) == (min(want // 2, n - 1), min(want - want // 2, n - 1))
        pads.append((lo, hi))
    pad = [(0, 0)] * (len(shape) - 2) + (pads or [(0, 0), (0, 0)])
    assert np.array_equal(got.numpy(), np.pad(x.numpy(), pad, mode="reflect"))
    assert torch.equal(crop_border(got, (top, left, h, w)), x)


def test_a_mirrored_border_is_the_model_on_the_mirrored_frame_and_keeps_its_edge():
    # A zero-padded 7x7 box blur: the frame's outer 3 px see the zero padding (a dark rim),
    # as a trained network's edge pixels see its zero padding.
    blur = torch.nn.Conv2d(6, 3, 7, padding=3, bias=False)
    with torch.no_grad():
        blur.weight.zero_()
        for c in range(3):
            blur.weight[c, 3 + c] = 1.0 / 49  # the second frame's channel c, blurred

    def fn(x):  # (B, T, 3, h, w) -> (B, 3, h, w)
        return blur(x.flatten(1, 2))

    frames = torch.rand(2, 3, 70, 110) * 2 - 1
    mirrored = torch.from_numpy(np.pad(frames.numpy(), ((0, 0), (0, 0), (5, 5), (5, 5)), mode="reflect"))
    with torch.no_grad():
        want = fn(mirrored[None])[0, :, 5:-5, 5:-5]  # the slow obvious reference
        for tile, overlap in ((200, 0), (48, 24)):  # one tile, and 3x4 tiles
            got = tiled_apply(fn, frames, tile, overlap, batch=2, border=5)
            assert got.shape == (3, 70, 110) and (got - want).abs().max().item() < 1e-5
        flat = torch.full((2, 3, 40, 60), 0.5)  # a flat frame: the blur must leave it as it is
        assert (tiled_apply(fn, flat, 200, 0, border=0) - 0.5).abs().max().item() > 0.1  # the rim
        assert (tiled_apply(fn, flat, 200, 0, border=3) - 0.5).abs().max().item() < 1e-6


def test_model_method_with_and_without_feature_cache(tmp_path):
    from marinesnow.models.checkpoint import save_model

    ckpt = save_model(_tiny(depths=[1, 1], heads=[2, 2]), tmp_path / "m.pt")
    frames = rng.integers(0, 256, (6, 40, 72, 3), dtype=np.uint8)
    src = tmp_path / "in.mkv"
    video.write_video(src, frames, 10)
    outs = {}
    for cache in (True, False):
        spec = {"kind": "model", "checkpoint": str(ckpt), "tile": 32, "overlap": 8, "batch": 3, "cache": cache}
        method = registry.make_method("m", spec)
        assert method.indexed == cache
        out = tmp_path / f"out_{cache}.mkv"
        enhance.enhance_video(src, out, method, progress=False)
        outs[cache] = video.read_video(out).astype(int)
    assert outs[True].shape == frames.shape
    # equal up to float rounding, which can move a value across a .5 step of the uint8 output
    assert np.abs(outs[True] - outs[False]).max() <= 1


def _seams(fn, frames, tile, overlap):
    """``seam_step`` of ``fn`` tiled with feathering and with hard cuts."""
    from marinesnow.enhance import tiling

    with torch.no_grad():
        full = fn(frames[None])[0]
        feathered = tiling.seam_step(tiled_apply(fn, frames, tile, overlap, 2) - full, full, tile, overlap)
        hard = tiling.seam_step(tiled_apply(fn, frames, tile, overlap, 2, feather=False) - full, full, tile, overlap)
    return feathered, hard


def _textured(t, h, w, seed=0):
    g = torch.Generator().manual_seed(seed)
    base = torch.nn.functional.interpolate(torch.rand(1, 3, h // 15 + 1, w // 15 + 1, generator=g), size=(h, w),
                                           mode="bicubic")[0]
    return (base + 0.03 * torch.randn(t, 3, h, w, generator=g)).clamp(0, 1) * 2 - 1


def test_feathering_spreads_the_hand_over_where_tiles_see_less_context():
    # A model whose edge effect reaches past the overlap's dead quarter and its middle (a
    # zero-padded 41x41 box blur: tiles darken within 20 px of their edges, as the trained model
    # errs within ~40 px of a tile edge), so tiled differs from untiled near the borders.
    blur = torch.nn.Conv2d(9, 3, 41, padding=20, bias=False)
    torch.nn.init.constant_(blur.weight, 1.0 / (9 * 41 * 41))

    def fn(x):
        return blur(x.flatten(1, 2))

    feathered, hard = _seams(fn, _textured(3, 90, 150), tile=64, overlap=32)
    assert hard > 1.5               # a hard cut: a step larger than the image's own (measured 2.5)
    assert feathered < 0.5 * hard   # feathering spreads it over the ramp (measured 0.89)


def test_the_feature_cache_tells_frames_with_equal_pixel_sums_apart():
    # Two frames whose pixels are a permutation of each other have the same sum (the old
    # fingerprint): the cache must still see that the frame under an index changed.
    from marinesnow.enhance.model import StreamingTiledModel, frame_fingerprint

    model = _tiny(depths=[1, 1], heads=[2, 2])
    win = torch.rand(5, 3, 24, 24) * 2 - 1
    swapped = win.clone()
    swapped[2, :, 0, 0], swapped[2, :, 5, 7] = win[2, :, 5, 7], win[2, :, 0, 0]
    assert float(swapped.double().sum()) == float(win.double().sum())
    assert frame_fingerprint(swapped[2]) != frame_fingerprint(win[2])
    stream = StreamingTiledModel(model, tile=24, overlap=0, batch=1)
    idx = [0, 1, 2, 3, 4]
    with torch.inference_mode():
        stream(win, idx)
        before = stream.computed
        got = stream(swapped, idx)
        assert stream.computed == before + 1  # only the changed frame is computed again
        assert (got - tiled_apply(model, swapped, 24, 0, 1)).abs().max().item() < 1e-5
