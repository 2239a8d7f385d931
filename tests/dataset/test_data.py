"""The on-the-fly pair Dataset against an independent composition from the manifest rows."""

from __future__ import annotations

import pickle

import numpy as np
import pyarrow.parquet as pq
import pytest
import torch

from marinesnow.dataset.codec import h264_roundtrip
from marinesnow.dataset.compose import ClipMeta, compose_pair
from marinesnow.dataset.manifest import DatasetSpec, build_manifest
from marinesnow.dataset.pairs import PairDataset
from marinesnow.outputs import write_json

W, H, MW, MH = 96, 64, 40, 32


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("data")
    rng = np.random.default_rng(0)
    # Values that never clip: snowy - clean is the mask exactly.
    clean = {"a": rng.integers(60, 190, (30, H, W, 3), dtype=np.uint8),
             "b": rng.integers(60, 190, (25, H, W, 3), dtype=np.uint8)}
    snow = rng.integers(-40, 41, (2, 12, MH, MW, 3)).astype(np.int16)
    for cid, arr in clean.items():
        np.save(tmp / f"{cid}.npy", arr)
    np.save(tmp / "s.npy", snow)
    metas = [ClipMeta(c, len(a), W, H) for c, a in clean.items()]
    mmeta = [ClipMeta(f"s/p{k}", 12, MW, MH) for k in range(2)]
    spec = DatasetSpec(3, {"train": 4, "test": 2}, {"train": 20, "test": 20}, "pingpong", ("b",), ())
    summary = build_manifest(metas, mmeta, spec, tmp / "manifest.parquet", tmp / "sequences.parquet",
                             tmp / "summary.json")
    summary["stores"] = {"clean": {c: str(tmp / f"{c}.npy") for c in clean}, "masks": {"s": str(tmp / "s.npy")}}
    write_json(tmp / "summary.json", summary)
    masks = {f"s/p{k}": snow[k] for k in range(2)}
    return tmp, clean, masks


def make(world, **kw):
    tmp, clean, masks = world
    return PairDataset(tmp / "manifest.parquet", tmp / "sequences.parquet", clean, masks, **kw)


def rows(world, split):
    t = pq.read_table(world[0] / "manifest.parquet").to_pylist()
    return [r for r in t if r["split"] == split]


def test_test_items_are_the_composed_pairs(world):
    _, clean, masks = world
    ds = make(world, split="test", frames=5)
    rs = rows(world, "test")
    assert len(ds) == len(rs) == 40
    for i in (0, 1, 7, 19, 20, 39):
        r = rs[i]
        snowy, target = ds[i]
        assert snowy.shape == (5, 3, MH, MW) and target.shape == (3, MH, MW) and snowy.dtype == torch.float32
        want_s, want_c = compose_pair(clean[r["clean_clip"]][r["clean_frame"]], masks[r["mask"]][r["mask_frame"]],
                                      r["dx"], r["dy"])
        got_s = (snowy[2].permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
        got_c = (target.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
        assert np.array_equal(got_s, want_s) and np.array_equal(got_c, want_c)
        # neighbours: the pairs at j-2 .. j+2 of the same sequence, clamped at its ends
        seq = [q for q in rs if q["sequence"] == r["sequence"]]
        for k, d in enumerate(range(-2, 3)):
            q = seq[min(max(r["frame"] + d, 0), len(seq) - 1)]
            want, _ = compose_pair(clean[q["clean_clip"]][q["clean_frame"]], masks[q["mask"]][q["mask_frame"]],
                                   q["dx"], q["dy"])
            assert np.array_equal(ds.frames_of(i)[0][k], want)
    s0 = ds.frames_of(0)[0]
    assert np.array_equal(s0[0], s0[2]) and np.array_equal(s0[1], s0[2])  # frame 0: j-2, j-1 clamp to 0
    assert {r["clean_clip"] for r in rs} == {"b"}  # the holdout


def test_train_crops_and_flips_keep_snow_and_clean_aligned(world):
    _, clean, masks = world
    ds = make(world, split="train", crop=24, hflip=True, vflip=True, seed=5)
    rs = rows(world, "train")
    seen_flips, seen_windows = set(), set()
    for i in range(0, len(ds), 3):
        r = rs[i]
        snowy, target = ds[i]
        assert snowy.shape == (5, 3, 24, 24) and target.shape == (3, 24, 24)
        cx, cy, cw, ch = ds.window(i)
        seen_windows.add((cx, cy))
        m = masks[r["mask"]][r["mask_frame"], cy:cy + ch, cx:cx + cw].astype(np.int16)
        c = clean[r["clean_clip"]][r["clean_frame"], r["dy"] + cy:r["dy"] + cy + ch, r["dx"] + cx:r["dx"] + cx + cw]
        got_m = np.rint((snowy[2] - target).permute(1, 2, 0).numpy() * 255).astype(np.int16)
        got_c = np.rint(target.permute(1, 2, 0).numpy() * 255).astype(np.uint8)
        for hf in (False, True):
            for vf in (False, True):
                mm, cc = m, c
                if hf:
                    mm, cc = mm[:, ::-1], cc[:, ::-1]
                if vf:
                    mm, cc = mm[::-1], cc[::-1]
                if np.array_equal(got_m, mm) and np.array_equal(got_c, cc):
                    seen_flips.add((hf, vf))
                    break
            else:
                continue
            break
        else:
            pytest.fail(f"item {i}: snowy - clean is no flip of the mask window")
    assert len(seen_flips) >= 3 and len(seen_windows) > 5


def test_determinism_and_epochs(world):
    a = make(world, crop=24, hflip=True, seed=1)
    b = make(world, crop=24, hflip=True, seed=1)
    for i in (0, 13, 50):
        assert all(torch.equal(x, y) for x, y in zip(a[i], b[i]))
    w0 = [a.window(i) for i in range(20)]
    a.set_epoch(1)
    assert [a.window(i) for i in range(20)] != w0
    t = make(world, split="test", crop=24)
    assert t.window(3) == ((MW - 24) // 2, (MH - 24) // 2, 24, 24) == t.window(3)  # centre, fixed


def test_from_summary_and_loader(world):
    tmp, _, _ = world
    ds = PairDataset.from_summary(tmp / "summary.json", split="train", crop=16, seed=2)
    ref = make(world, crop=16, seed=2)
    assert len(ds) == len(ref) == 80
    assert all(torch.equal(x, y) for x, y in zip(ds[11], ref[11]))
    batch = next(iter(torch.utils.data.DataLoader(ds, batch_size=4)))
    assert batch[0].shape == (4, 5, 3, 16, 16) and batch[1].shape == (4, 3, 16, 16)
    # pickling (spawned DataLoader workers) reopens the stores instead of copying them
    blob = pickle.dumps(ds)
    assert len(blob) < 100_000
    back = pickle.loads(blob)
    assert isinstance(back.clean["a"], np.memmap)
    assert all(torch.equal(x, y) for x, y in zip(back[11], ref[11]))
    with pytest.raises(IndexError):
        ds[len(ds)]
    with pytest.raises(ValueError, match="odd"):
        make(world, frames=4)


def _snow_sums(mask_seq, t, window, gain):
    """Every layer the heavier-snow augmentation may give at mask frame ``t`` (slow and obvious:
    flip the whole mask, then crop): ``{(layers, shift1, shift2): rint(gain * sum)}``."""
    cx, cy, cw, ch = window
    L = mask_seq.shape[0]
    rot = mask_seq[:, ::-1, ::-1].astype(np.float64)  # rotated by 180 degrees
    mir = mask_seq[:, :, ::-1].astype(np.float64)  # mirrored left-right

    def crop(a, k):
        return a[k, cy:cy + ch, cx:cx + cw]

    def flakes(a):  # the pixels over 8 levels in some channel
        return a * np.array([[[max(abs(v) for v in px) > 8] for px in row] for row in a])

    out = {(1, 0, 0): crop(mask_seq.astype(np.float64), t)}
    for s1 in range(1, L):
        out[(2, s1, 0)] = out[(1, 0, 0)] + flakes(crop(rot, (t + s1) % L))
        for s2 in range(1, L):
            out[(3, s1, s2)] = out[(2, s1, 0)] + flakes(crop(mir, (t + s2) % L))
    return {k: np.rint(_gained(v, gain)).astype(np.int16) for k, v in out.items()}


def _gained(v, gain, floor=8.0):
    mag = np.abs(v)
    return np.sign(v) * np.where(mag <= floor, mag, floor + gain * (mag - floor))


def test_heavier_snow_is_a_gain_times_a_sum_of_real_mask_layers(world):
    _, clean, masks = world
    rs = rows(world, "train")
    plain = make(world, split="train", frames=3, crop=24, seed=4)
    same = make(world, split="train", frames=3, crop=24, seed=4, snow={"gain": [1.0, 1.0], "layers": 1})
    heavy = make(world, split="train", frames=3, crop=24, seed=4, snow={"gain": [1.5, 1.5], "layers": 3})
    gained = make(world, split="train", frames=3, crop=24, seed=4, snow={"gain": [0.5, 2.0], "layers": 1})
    counts = set()
    for i in range(0, len(plain), 4):
        r = rs[i]
        assert all(np.array_equal(a, b) for a, b in zip(plain.frames_of(i), same.frames_of(i)))  # the default
        snowy, target = heavy.frames_of(i)
        assert np.array_equal(target, plain.frames_of(i)[1]) and heavy.window(i) == plain.window(i)
        t16 = target.astype(np.int16)
        got = snowy[1].astype(np.int16) - t16  # the sum clipped to [0, 255] as composition clips
        cands = _snow_sums(masks[r["mask"]], r["mask_frame"], heavy.window(i), 1.5)
        hits = [k for k, v in cands.items() if np.array_equal(got, np.clip(v, -t16, 255 - t16))]
        assert hits, f"item {i}: the heavier snow is no sum of mask layers"
        counts.add(hits[0][0])
        # the gain alone: snowy - clean = rint(M's part over 8 levels times g) for one g in [0.5, 2]
        s2, t2 = gained.frames_of(i)
        m = masks[r["mask"]][r["mask_frame"]][gained.window(i)[1]:][:24, gained.window(i)[0]:][:, :24].astype(np.float64)
        d = s2[1].astype(np.int16) - t2.astype(np.int16)
        inside = (s2[1] > 0) & (s2[1] < 255)  # where the sum did not clip
        low = (np.abs(m) <= 8) & inside
        assert np.array_equal(d[low], m[low]) and inside.mean() > 0.8  # the noise floor is kept as it is
        nz = (np.abs(m) > 8) & inside
        # every pixel bounds g: |d - sign(m) (8 + g (|m| - 8))| <= 1/2; one g must satisfy them all
        x, y = np.abs(m[nz]) - 8, np.sign(m[nz]) * d[nz] - 8
        lo, hi = np.max((y - 0.5) / x), np.min((y + 0.5) / x)
        assert lo <= hi + 1e-6 and lo <= 2.0 + 1e-6 and hi >= 0.5 - 1e-6, f"item {i}: no gain gives this layer"
    assert counts == {1, 2, 3}
    test = make(world, split="test", frames=3, snow={"gain": [2.0, 2.0], "layers": 3})
    ref = make(world, split="test", frames=3)
    assert all(np.array_equal(a, b) for a, b in zip(test.frames_of(5), ref.frames_of(5)))  # training items only
    with pytest.raises(ValueError, match="snow"):
        make(world, split="train", snow={"gain": [2.0, 1.0], "layers": 1})


def test_snow_free_items_are_their_clean_frames_and_the_rest_stay_as_they_were(world):
    plain = make(world, split="train", frames=3, crop=24, seed=4, snow={"gain": [1.5, 1.5], "layers": 2})
    free = make(world, split="train", frames=3, crop=24, seed=4,
                snow={"gain": [1.5, 1.5], "layers": 2, "free": 0.5})
    zero = make_zero_snow(world, frames=3, crop=24, seed=4)
    kinds = []
    for i in range(len(plain)):
        (s0, t0), (s1, t1) = plain.frames_of(i), free.frames_of(i)
        assert np.array_equal(t0, t1) and free.window(i) == plain.window(i)
        if np.array_equal(s0, s1):
            kinds.append("snow")
            continue
        kinds.append("free")
        # no snow: the centre input is the target, and the neighbours are the clean neighbours
        # (the plain item's frames minus their snow cannot be recovered where it clipped, so
        # compare with the same item of a dataset that has no snow layer at all: zero masks)
        assert np.array_equal(s1[1], t1)
        assert np.array_equal(zero.frames_of(i)[0], s1)
    assert 0.3 < kinds.count("free") / len(kinds) < 0.7  # about the share asked for
    everything = make(world, split="train", frames=3, crop=24, seed=4, snow={"free": 1.0})
    assert all(np.array_equal(everything.frames_of(i)[0][1], everything.frames_of(i)[1]) for i in range(0, 80, 7))
    test = make(world, split="test", frames=3, snow={"free": 1.0, "overlay": 1.0})
    ref = make(world, split="test", frames=3)
    assert all(np.array_equal(a, b) for a, b in zip(test.frames_of(3), ref.frames_of(3)))  # training items only
    for bad in ({"free": 1.5}, {"overlay": -0.1}):
        with pytest.raises(ValueError, match="free and overlay"):
            make(world, split="train", snow=bad)


def make_zero_snow(world, **kw):
    tmp, clean, masks = world
    zeros = {k: np.zeros_like(v) for k, v in masks.items()}
    return PairDataset(tmp / "manifest.parquet", tmp / "sequences.parquet", clean, zeros, split="train", **kw)


def test_overlays_are_burnt_into_input_and_target_alike_and_their_digits_change(world):
    plain = make(world, split="train", frames=5, crop=48, seed=2)
    ov = make(world, split="train", frames=5, crop=48, seed=2, snow={"overlay": 1.0})
    zero = make_zero_snow(world, frames=5, crop=48, seed=2)
    zero_ov = make_zero_snow(world, frames=5, crop=48, seed=2, snow={"overlay": 1.0})
    rs = rows(world, "train")
    for i in range(0, len(plain), 9):
        (s0, t0), (s1, t1) = plain.frames_of(i), ov.frames_of(i)
        text = np.any(t1 != t0, axis=-1)
        assert text.any(), f"item {i}: no overlay drawn"
        # the snow is composited over the text: snowy - target is the same snow layer as without it
        m = world[2][rs[i]["mask"]][rs[i]["mask_frame"]]
        cx, cy, cw, ch = ov.window(i)
        layer = m[cy:cy + ch, cx:cx + cw].astype(np.int16)
        want = np.clip(t1.astype(np.int16) + layer, 0, 255)
        assert np.array_equal(s1[2].astype(np.int16), want)
        assert np.array_equal(s1[2][~text], s0[2][~text])  # off the text, the input is the plain item's
        # the timecode's frame digits differ between frames; the text is the same draw otherwise
        z, z_ov = zero.frames_of(i)[0], zero_ov.frames_of(i)[0]
        drawn = [np.any(z_ov[k] != z[k], axis=-1) for k in range(5)]
        assert all(d.any() for d in drawn)
        assert not np.array_equal(drawn[1], drawn[2]) or not np.array_equal(drawn[2], drawn[3])


def test_an_overlay_timecode_counts_frames_and_carries_over():
    from marinesnow.dataset.overlay import FPS, overlay_spec

    o = overlay_spec(np.random.default_rng(3), 96, 96)
    h, m, s, f = (int(v) for v in o.lines(0)[0].split(":"))
    total = ((h * 60 + m) * 60 + s) * FPS + f
    for t in (-2, -1, 1, 2, FPS, 3600 * FPS):
        h2, m2, s2, f2 = (int(v) for v in o.lines(t)[0].split(":"))
        assert (((h2 * 60 + m2) * 60 + s2) * FPS + f2) % (24 * 3600 * FPS) == (total + t) % (24 * 3600 * FPS)
        assert 0 <= f2 < FPS and 0 <= s2 < 60 and 0 <= m2 < 60


def test_codec_items_are_the_plain_items_through_h264_and_their_clean_window_likewise(world):
    tmp, clean, masks = world
    rng = np.random.default_rng(1)  # flakes on 2 % of the pixels, as snow is: not noise everywhere
    sparse = {k: v * (rng.random(v.shape[:-1]) < 0.02)[..., None].astype(np.int16) for k, v in masks.items()}

    def make(world, **kw):
        return PairDataset(tmp / "manifest.parquet", tmp / "sequences.parquet", clean, sparse, **kw)

    kw = dict(split="train", frames=3, crop=24, seed=4)
    plain, zero = make(world, **kw), make_zero_snow(world, frames=3, crop=24, seed=4)
    coded = make(world, **kw, codec={"share": 0.5, "crf": [20, 26], "dilate": 2})
    kinds, crfs = [], set()
    for i in range(0, len(plain), 3):
        (s0, t0), (s1, t1) = plain.frames_of(i), coded.frames_of(i)
        crf = coded._crf(i)
        if crf is None:
            kinds.append("plain")
            assert np.array_equal(s0, s1) and np.array_equal(t0, t1)
            continue
        kinds.append("coded")
        crfs.add(crf)
        assert 20 <= crf <= 26
        assert np.array_equal(s1, h264_roundtrip(s0, crf))
        clean_window = zero.frames_of(i)[0]  # no snow: the item's clean frames
        assert np.array_equal(clean_window[1], t0)
        # the target: the coded clean centre within 2 px of a pixel whose snow is over 10 levels,
        # the coded input elsewhere (slowly: the distance of every pixel to every snow pixel)
        snow = np.argwhere(np.abs(s0[1].astype(int) - t0).max(-1) > 10)
        yy, xx = np.mgrid[0:t0.shape[0], 0:t0.shape[1]]
        near = np.zeros(t0.shape[:2], bool)
        for y, x in snow:
            near |= (np.abs(yy - y) <= 2) & (np.abs(xx - x) <= 2)
        assert 0 < near.mean() < 1
        want = np.where(near[..., None], h264_roundtrip(clean_window, crf)[1], s1[1])
        assert np.array_equal(t1, want)
    assert 0.25 < kinds.count("coded") / len(kinds) < 0.75 and len(crfs) > 1
    # a snow-free item through the codec: its input centre is its target exactly
    free = make(world, **kw, snow={"free": 1.0}, codec={"share": 1.0})
    s, t = free.frames_of(5)
    assert np.array_equal(s[1], t) and free._crf(5) is not None
    # test items never go through it
    test = make(world, split="test", frames=3, codec={"share": 1.0})
    assert all(np.array_equal(a, b) for a, b in zip(test.frames_of(2), make(world, split="test", frames=3).frames_of(2)))
    for bad in ({"share": 2.0}, {"share": 0.5, "crf": [30, 20]}, {"share": 0.5, "crf": [20, 60]}, {"dilate": -1}):
        with pytest.raises(ValueError, match="codec"):
            make(world, split="train", codec=bad)
