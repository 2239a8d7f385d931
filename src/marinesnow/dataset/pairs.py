"""A torch Dataset that composes (snowy, clean) pairs on the fly from the manifest.

Item ``i`` is pair ``i`` of one split of the manifest: ``(snowy, clean)`` with

* ``snowy``: ``(T, 3, h, w)`` float32 in [0, 1], the T (default 5) composed frames centred on
  the pair's frame ``j`` (neighbours ``j − r … j + r``, clamped to the sequence: the first and
  last frames repeat at the sequence's ends);
* ``clean``: ``(3, h, w)`` float32, the clean centre frame.

Training items take a random ``crop × crop`` window, random flips and (with ``colour``) a random
colour transform of the clean frames — brightness, white balance, gamma, offset, one draw per
item applied before the snow is composited, so ``snowy − clean`` stays the exact snow layer —
drawn from
``SeedSequence([seed, epoch, i])`` (so workers and reruns agree; call :meth:`set_epoch`);
``snow`` can make the snow heavier and add hard negatives: a share of items with no snow
(``free``) and a share with burnt-in text in input and target alike (``overlay``,
:mod:`marinesnow.dataset.overlay`); ``codec`` passes a share of items through H.264 at a CRF drawn
per item (:mod:`marinesnow.dataset.codec`): the snowy window, and the clean window at the same
settings for the target near the snow (:func:`codec_target`), so the pair is a delivery with and
without its snow;
test items are deterministic: the centre crop, or the whole patch if ``crop`` is None.

Frames come from memory-mapped stores (:mod:`marinesnow.store`): only the cropped windows of
the needed frames are read; no video is decoded here.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import torch

from ..errors import UserError
from .codec import h264_roundtrip
from .compose import add_snow, mask_frame_index
from .overlay import Overlay, burn, overlay_spec
from .store import open_store


class PairDataset(torch.utils.data.Dataset):
    """Pairs of one split, composed on the fly.

    ``pairs``/``sequences``: the manifest tables (pyarrow Tables or paths to the Parquet
    files); ``clean``: clean clip id -> ``(N, H, W, 3)`` uint8 array; ``masks``: mask id ->
    ``(N, h, w, 3)`` int16 array (memory maps in practice).
    """

    def __init__(self, pairs, sequences, clean: Mapping[str, np.ndarray], masks: Mapping[str, np.ndarray], *,
                 split: str = "train", frames: int = 5, crop: int | None = None, hflip: bool = False,
                 vflip: bool = False, train: bool | None = None, seed: int = 0, colour: dict | None = None,
                 snow: dict | None = None, codec: dict | None = None):
        if frames < 1 or frames % 2 == 0:
            raise ValueError(f"frames must be odd and >= 1, got {frames}")
        pairs = pq.read_table(pairs) if isinstance(pairs, (str, Path)) else pairs
        sequences = pq.read_table(sequences) if isinstance(sequences, (str, Path)) else sequences
        keep = np.asarray(pairs.column("split").to_numpy(zero_copy_only=False) == split)
        self.seq_of = pairs.column("sequence").to_numpy()[keep].astype(np.int64)
        self.frame_of = pairs.column("frame").to_numpy()[keep].astype(np.int64)
        s = {name: sequences.column(name).to_pylist() for name in sequences.column_names}
        self.seqs = {sid: {k: s[k][r] for k in s} for r, sid in enumerate(s["sequence"])}
        for sid in np.unique(self.seq_of):
            q = self.seqs[int(sid)]
            if q["clean_clip"] not in clean:
                raise UserError(q["clean_clip"], "clean clip of the manifest has no frame store")
            if q["mask"] not in masks:
                raise UserError(q["mask"], "mask of the manifest has no mask store")
        self.clean, self.masks = clean, masks
        self.split, self.radius, self.crop = split, frames // 2, crop
        self.train = (split == "train") if train is None else train
        self.hflip, self.vflip = hflip and self.train, vflip and self.train
        self.colour = colour if (colour and colour.get("enabled", True) and self.train) else None
        # heavier snow (dataset.augment.snow), training items only; the default is the masks as they are
        gain = tuple(float(g) for g in (snow or {}).get("gain", (1.0, 1.0)))
        layers = int((snow or {}).get("layers", 1))
        floor = float((snow or {}).get("floor", 8.0))
        if len(gain) != 2 or not 0 <= gain[0] <= gain[1] or layers < 1 or floor < 0:
            raise ValueError(f"snow needs gain [low, high] with 0 <= low <= high, layers >= 1 and floor >= 0, "
                             f"got {snow!r}")
        self.snow = (gain, layers, floor) if self.train and (gain != (1.0, 1.0) or layers > 1) else None
        # hard negatives, training items only: a share with no snow at all, a share with burnt-in text
        free, overlay = (float((snow or {}).get(k, 0.0)) for k in ("free", "overlay"))
        if not (0 <= free <= 1 and 0 <= overlay <= 1):
            raise ValueError(f"snow needs free and overlay shares in [0, 1], got {snow!r}")
        self.free, self.overlay = (free, overlay) if self.train else (0.0, 0.0)
        # the delivery codec, training items only: a share of items through H.264 at a CRF in [low, high]
        share, crf = float((codec or {}).get("share", 0.0)), tuple(int(c) for c in (codec or {}).get("crf", (23, 23)))
        reach = int((codec or {}).get("dilate", 4))
        if not 0 <= share <= 1 or len(crf) != 2 or not 0 <= crf[0] <= crf[1] <= 51 or reach < 0:
            raise ValueError(f"codec needs a share in [0, 1], crf [low, high] with 0 <= low <= high <= 51 and "
                             f"dilate >= 0, got {codec!r}")
        self.codec = (share, crf, reach) if self.train and share > 0 else None
        self.seed, self.epoch = seed, 0
        self._store_paths = None

    @classmethod
    def from_summary(cls, summary: str | Path, split: str = "train", root: str | Path | None = None,
                     **kwargs) -> PairDataset:
        """Open the dataset a ``summary.json`` describes (paths relative to ``root``, default cwd)."""
        summary = Path(summary)
        try:
            info = json.loads(summary.read_text())
        except FileNotFoundError:
            raise UserError(summary, "does not exist (build it with the dataset rules)") from None
        root = Path(root) if root is not None else Path.cwd()
        stores = info.get("stores") or {}
        paths = ({cid: str(root / p) for cid, p in (stores.get("clean") or {}).items()},
                 {clip_id: str(root / p) for clip_id, p in (stores.get("masks") or {}).items()})
        clean, masks = _open_stores(*paths)
        ds = cls(root / info["manifest"]["path"], root / info["sequence_table"]["path"], clean, masks,
                 split=split, **kwargs)
        ds._store_paths = paths
        return ds

    def __getstate__(self) -> dict:
        # A memory map pickles as a full copy of its data; workers started by 'spawn' (or
        # 'forkserver') reopen the stores from their paths instead.
        state = dict(self.__dict__)
        if state.get("_store_paths") is not None:
            state["clean"], state["masks"] = None, None
        return state

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        if self.clean is None:
            self.clean, self.masks = _open_stores(*self._store_paths)

    def set_epoch(self, epoch: int) -> None:
        """Reseed the random crops and flips for a new epoch."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.seq_of)

    def window(self, i: int) -> tuple[int, int, int, int]:
        """The crop of item ``i`` within its patch: ``(cx, cy, w, h)``."""
        q = self.seqs[int(self.seq_of[i])]
        W, H = q["width"], q["height"]
        c = self.crop
        if c is None or (c >= W and c >= H):
            return 0, 0, W, H
        cw, ch = min(c, W), min(c, H)
        if not self.train:
            return (W - cw) // 2, (H - ch) // 2, cw, ch
        rng = self._rng(i)
        return int(rng.integers(W - cw + 1)), int(rng.integers(H - ch + 1)), cw, ch

    def _rng(self, i: int, stream: int = 0) -> np.random.Generator:
        return np.random.default_rng(np.random.SeedSequence([self.seed, self.epoch, int(i), stream]))

    def frames_of(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Item ``i`` as arrays: snowy ``(T, h, w, 3)`` uint8 and clean ``(h, w, 3)`` uint8 (no flips)."""
        q = self.seqs[int(self.seq_of[i])]
        j = int(self.frame_of[i])
        cx, cy, cw, ch = self.window(i)
        clean = self.clean[q["clean_clip"]]
        mask = self.masks[q["mask"]]
        x0, y0 = q["dx"] + cx, q["dy"] + cy
        js = np.clip(np.arange(j - self.radius, j + self.radius + 1), 0, q["length"] - 1)
        mts = mask_frame_index(js, q["mask_start"], q["mask_length"], q["continuation"])
        lut = colour_lut(self._rng(i, 2), self.colour) if self.colour else None
        no_snow, text = self._hard_negative(i, cw, ch)
        snowy = np.empty((len(js), ch, cw, 3), np.uint8)
        crf = self._crf(i)
        srcs = np.empty_like(snowy) if crf is not None else None
        layer = self._snow_layer(i, mask, mts, cx, cy, cw, ch) if self.snow and not no_snow else None
        for k, (jj, mt) in enumerate(zip(js, mts)):
            src = _recolour(clean[q["clean_start"] + jj, y0:y0 + ch, x0:x0 + cw], lut)
            if text is not None:  # a copy: the store is a read-only memory map
                src = burn(np.array(src), text, k - self.radius)
            if srcs is not None:
                srcs[k] = src
            if no_snow:
                snowy[k] = src
            else:
                add_snow(src, mask[mt, cy:cy + ch, cx:cx + cw] if layer is None else layer[k], out=snowy[k])
        if crf is not None:  # the window's centre is frame j (js[radius] == j): its clean frame is the target's
            coded = h264_roundtrip(snowy, crf)
            return coded, codec_target(coded[self.radius], h264_roundtrip(srcs, crf)[self.radius],
                                       snowy[self.radius], srcs[self.radius], self.codec[2])
        target = np.array(_recolour(clean[q["clean_start"] + j, y0:y0 + ch, x0:x0 + cw], lut))
        if text is not None:
            burn(target, text, 0)
        return snowy, target

    def _crf(self, i: int) -> int | None:
        """Item ``i``'s H.264 CRF if it goes through the codec (``codec.share``), else None."""
        if self.codec is None:
            return None
        (share, (lo, hi), _), rng = self.codec, self._rng(i, 6)
        return int(rng.integers(lo, hi + 1)) if rng.random() < share else None

    def _hard_negative(self, i: int, cw: int, ch: int) -> tuple[bool, Overlay | None]:
        """Whether item ``i`` goes without snow (``snow.free``) and its burnt-in overlay, if any
        (``snow.overlay``): drawn from streams of their own, so other items' draws stay as they are."""
        if not (self.free or self.overlay):
            return False, None
        u = self._rng(i, 4).random(2)
        return bool(u[0] < self.free), (overlay_spec(self._rng(i, 5), cw, ch) if u[1] < self.overlay else None)

    def _snow_layer(self, i: int, mask: np.ndarray, mts: np.ndarray, cx: int, cy: int, cw: int, ch: int) -> np.ndarray:
        """Item ``i``'s heavier snow, ``(T, ch, cw, 3)`` int16.

        ``S`` is the sum of 1 to ``layers`` layers: layer 0 is the drawn mask's crop at frames
        ``mts``; layer 1 the same mask rotated by 180°, layer 2 mirrored left-right, each at
        frames shifted by a random offset (modulo the mask's length), cropped at the same window
        and kept only where it exceeds ``floor`` levels in some channel (its flakes: summed
        noise would be heavier noise). Each is a real snow sample of its own, and the sum is
        denser snow over the same scene. Then the contrast above ``floor`` is scaled by
        ``gain``: ``rint(sign(S) · (min(|S|, floor) + gain · max(|S| − floor, 0)))``, so the
        masks' few levels of sensor noise stay as they are (a plain gain of 3 puts 44 % of a
        hover mask's pixels over 10 levels)."""
        (g0, g1), most, floor = self.snow
        rng = self._rng(i, 3)
        n, gain = int(rng.integers(1, most + 1)), float(rng.uniform(g0, g1))
        L, h, w = mask.shape[0], mask.shape[1], mask.shape[2]
        acc = mask[mts, cy:cy + ch, cx:cx + cw].astype(np.float32)
        for k in range(1, n):
            t = (mts + int(rng.integers(1, L))) % L if L > 1 else mts
            if k == 1:  # rotated by 180 degrees: the flipped mask's window is the mirrored window
                extra = mask[t, h - cy - ch:h - cy, w - cx - cw:w - cx][:, ::-1, ::-1]
            else:  # mirrored left-right
                extra = mask[t, cy:cy + ch, w - cx - cw:w - cx][:, :, ::-1]
            # its flakes only (three whole hover layers put 21 % of the pixels over 10 levels; flakes only, 6 %)
            acc += extra * (np.abs(extra).max(axis=-1, keepdims=True) > floor)
        mag = np.abs(acc)
        above = np.maximum(mag - np.float32(floor), 0)
        acc = np.sign(acc) * (mag - above + np.float32(gain) * above)
        return np.clip(np.rint(acc), -32768, 32767).astype(np.int16)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        if not 0 <= i < len(self):
            raise IndexError(i)
        snowy, target = self.frames_of(i)
        s, t = torch.from_numpy(snowy), torch.from_numpy(target)
        if self.hflip or self.vflip:
            hf, vf = self._rng(i, 1).random(2) < 0.5  # a stream of its own: crops stay as they are
            dims = [d for d, on in ((2, self.hflip and hf), (1, self.vflip and vf)) if on]
            if dims:  # flipped on uint8 in torch: far cheaper than a numpy copy of a reversed view
                s, t = s.flip(dims), t.flip([d - 1 for d in dims])
        return (s.permute(0, 3, 1, 2).to(torch.float32).div_(255),
                t.permute(2, 0, 1).to(torch.float32).div_(255))


#: grey levels of the composed snow layer above which a pixel is snow for :func:`codec_target`
#: (``train.loss.snow_threshold``'s default)
CODEC_SNOW_LEVELS = 10


def codec_target(coded_snowy: np.ndarray, coded_clean: np.ndarray, snowy: np.ndarray, clean: np.ndarray,
                 reach: int) -> np.ndarray:
    """The target of a codec item: the coded snowy centre itself, except within ``reach`` pixels
    of the composed snow (``|snowy − clean|`` over :data:`CODEC_SNOW_LEVELS` in some channel,
    before the codec), where it is the coded clean centre.

    Not the coded clean centre everywhere: one flake changes the encoder's predictions and
    quantisation far from itself (intra prediction, motion compensation), so the two codings of
    a demo window differ by 3.2 grey levels on average off the snow, and more than 10 levels on
    pixels of which only half lie within 4 px of a flake. That difference is not snow, the model
    cannot predict it, and a target carrying it teaches the model to change the scene. Within
    ``reach`` of the snow (the codec's 4x4 and 8x8 blocks smear a flake over its block) the snow
    as the codec left it is what is removed."""
    import cv2

    near = (np.abs(snowy.astype(np.int16) - clean).max(axis=-1) > CODEC_SNOW_LEVELS).astype(np.uint8)
    if reach > 0:
        near = cv2.dilate(near, np.ones((2 * reach + 1, 2 * reach + 1), np.uint8))
    return np.where(near[..., None] > 0, coded_clean, coded_snowy)


def colour_lut(rng: np.random.Generator, cfg: dict) -> np.ndarray:
    """A random colour transform as a ``(1, 256, 3)`` uint8 lookup table (``cv2.LUT``):
    ``v' = 255 · (gain_c · (v / 255) ^ gamma) + offset_c``, with ``gain_c`` the brightness times a
    per-channel white-balance gain (the keys of ``dataset.augment.colour``)."""
    b, w, g, o = (float(cfg[k]) for k in ("brightness", "white_balance", "gamma", "offset"))
    gain = rng.uniform(1 - b, 1 + b) * rng.uniform(1 - w, 1 + w, 3)
    gamma = float(np.exp(rng.uniform(-np.log1p(g), np.log1p(g))))
    offset = rng.uniform(-o, o, 3)
    v = (np.arange(256, dtype=np.float64) / 255.0)[:, None] ** gamma
    return np.clip(np.rint(255.0 * v * gain + offset), 0, 255).astype(np.uint8)[None]


def _recolour(frame: np.ndarray, lut: np.ndarray | None) -> np.ndarray:
    import cv2

    return frame if lut is None else cv2.LUT(np.ascontiguousarray(frame), lut)


def _open_stores(clean_paths: dict, mask_paths: dict) -> tuple[dict, dict]:
    """Memory-map the clean frame stores and the mask files (mask id ``<clip>/p<k>`` -> view)."""
    clean = {cid: open_store(p, np.uint8) for cid, p in clean_paths.items()}
    masks = {}
    for clip_id, p in mask_paths.items():
        arr = open_store(p, np.int16)
        for k in range(arr.shape[0]):
            masks[f"{clip_id}/p{k}"] = arr[k]
    return clean, masks


def materialize(summary: str | Path, split: str, out: str | Path, crop: int | None = None,
                limit: int | None = None, root: str | Path | None = None, progress: bool = False) -> int:
    """Write the pairs of ``split`` as PNG files; return how many.

    Layout: ``out/<sequence>/snowy/<frame>.png`` and ``out/<sequence>/clean/<frame>.png``
    (sequence and frame numbers zero-padded), plus ``out/pairs.csv`` listing every pair's
    manifest row. Deterministic (no flips; the centre crop if ``crop``). ``out`` is written
    under a temporary name and renamed at the end; it must not exist yet.
    """
    import csv
    import os

    import cv2

    from ..outputs import discard, temporary_path

    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise UserError(out, "exists and is not empty; remove it or choose another output folder")
    ds = PairDataset.from_summary(summary, split=split, root=root, frames=1, crop=crop, train=False)
    n = len(ds) if limit is None else min(limit, len(ds))
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_path(out)  # a folder: removed on SIGTERM, swept after SIGKILL, like any temporary file
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n, unit="pair", desc=str(out), mininterval=1.0)
    try:
        tmp.mkdir(parents=True)
        rows = []
        for i in range(n):
            snowy, clean = ds.frames_of(i)
            seq, j = int(ds.seq_of[i]), int(ds.frame_of[i])
            q = ds.seqs[seq]
            d = tmp / f"{seq:04d}"
            for kind, im in (("snowy", snowy[0]), ("clean", clean)):
                (d / kind).mkdir(parents=True, exist_ok=True)
                if not cv2.imwrite(str(d / kind / f"{j:05d}.png"), np.ascontiguousarray(im[:, :, ::-1])):
                    raise UserError(d / kind, "cannot write PNG files here")
            rows.append([split, seq, j, q["clean_clip"], q["clean_start"] + j, q["mask"],
                         mask_frame_index(j, q["mask_start"], q["mask_length"], q["continuation"]), q["dx"], q["dy"],
                         f"{seq:04d}/snowy/{j:05d}.png", f"{seq:04d}/clean/{j:05d}.png"])
            if bar is not None:
                bar.update()
        with open(tmp / "pairs.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["split", "sequence", "frame", "clean_clip", "clean_frame", "mask", "mask_frame", "dx", "dy",
                        "snowy", "clean"])
            w.writerows(rows)
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    finally:
        if bar is not None:
            bar.close()
        discard(tmp)
    return n
