"""Benchmark: on-the-fly composition of training items, 5 x 512 x 512, on one core.

The PairDataset reads crops of 5 clean frames and 5 masks from memory-mapped stores, composes
``clip(clean + mask, 0, 255)``, flips, and converts to float tensors (goal: >= 100 items/s on
one core). Peers on the same data in the same run:
  * decoding: reading the same 5 frames from the lossless FFV1 clip instead of the store
    (what composition would cost if it decoded video in the loop);
  * copy floor: only copying the 10 crops out of the stores (no arithmetic, no tensors).

    .venv/bin/python bench/bench_compose.py [--items 200]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np
import torch

from marinesnow.clips.video import read_frames, write_video
from marinesnow.dataset.compose import ClipMeta
from marinesnow.dataset.manifest import DatasetSpec, manifest_tables, plan_dataset
from marinesnow.dataset.pairs import PairDataset


def rate(fn, items: int, repeats: int = 3) -> float:
    """Items per CPU second of this (single-threaded) process: one core's throughput, which
    other jobs on a shared machine do not dilute the way they dilute wall time."""
    rs = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn(items)
        rs.append(items / (time.process_time() - t0))
    return statistics.median(rs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--items", type=int, default=200)
    ap.add_argument("--frames", type=int, default=60, help="frames per clean clip and mask in the stores")
    a = ap.parse_args()
    torch.set_num_threads(1)  # one core
    cv2.setNumThreads(1)

    rng = np.random.default_rng(0)
    n = a.frames
    tmp = Path(tempfile.mkdtemp(prefix="bench_compose_"))
    clean = rng.integers(0, 256, (n, 1080, 1920, 3), dtype=np.uint8)
    np.save(tmp / "clean.npy", clean)
    masks = np.zeros((1, n, 600, 550, 3), np.int16)
    masks[0] = rng.integers(-20, 120, (n, 600, 550, 3)).astype(np.int16)
    np.save(tmp / "masks.npy", masks)
    del masks
    stores = {"c": np.load(tmp / "clean.npy", mmap_mode="r")}
    mstores = {"s/p0": np.load(tmp / "masks.npy", mmap_mode="r")[0]}
    spec = DatasetSpec(0, {"train": 20, "test": 0}, {"train": n, "test": 1})
    plans = plan_dataset([ClipMeta("c", n, 1920, 1080)], [ClipMeta("s/p0", n, 550, 600)], spec)
    pairs, seqs = manifest_tables(plans)
    ds = PairDataset(pairs, seqs, stores, mstores, split="train", frames=5, crop=512, hflip=True, vflip=True)
    order = np.random.default_rng(1).permutation(len(ds))
    print(f"stores: clean {n}x1920x1080x3 uint8, masks {n}x550x600x3 int16 (memory-mapped, page cache warm); "
          f"{len(ds)} items; one thread; rates per CPU second of this process")

    def items(k):
        for i in order[:k]:
            ds[int(i)]

    def copies(k):
        for i in order[:k]:
            q = ds.seqs[int(ds.seq_of[i])]
            cx, cy, cw, ch = ds.window(int(i))
            j = int(ds.frame_of[i])
            for d in range(-2, 3):
                jj = min(max(j + d, 0), q["length"] - 1)
                np.array(stores["c"][q["clean_start"] + jj, q["dy"] + cy:q["dy"] + cy + ch, q["dx"] + cx:q["dx"] + cx + cw])
                np.array(mstores["s/p0"][jj % n, cy:cy + ch, cx:cx + cw])

    items(20)
    r_cold = rate(items, a.items, repeats=1)  # first touch of most pages: page faults
    for arr in (stores["c"], mstores["s/p0"]):  # map every page once, as epochs 2+ of training do
        for k in range(len(arr)):
            arr[k].sum(dtype=np.int64)
    r_items = rate(items, a.items)
    r_copy = rate(copies, a.items)

    # Decoding peer: 5 consecutive frames from an FFV1 clip (only 12 frames long: decoding
    # from a keyframe of an all-intra clip is the cheapest case).
    clip = tmp / "clean.mkv"
    del clean
    yy, xx = np.mgrid[0:1080, 0:1920]
    smooth = np.stack([(xx // 8) % 256, (yy // 5) % 256, ((xx + yy) // 12) % 256], -1).astype(np.int16)
    write_video(clip, (np.clip(smooth + rng.integers(-2, 3, smooth.shape), 0, 255).astype(np.uint8)
                       for _ in range(12)), Fraction(10))

    def decoded(k):
        for _ in range(k):
            for _f in read_frames(clip, Fraction(3, 10), Fraction(8, 10)):
                pass

    r_dec = rate(decoded, max(5, a.items // 20), repeats=1)
    print(f"compose items, first touch of the memory maps           {r_cold:8.1f} items/s")
    print(f"compose items (5x512x512 snowy + clean, float tensors)  {r_items:8.1f} items/s")
    print(f"copy floor (the 10 crops only)                          {r_copy:8.1f} items/s")
    print(f"decode 5 frames of FFV1 1920x1080 per item              {r_dec:8.1f} items/s")
    print("figure | peer | ratio")
    print(f"on-the-fly composition: {r_items:.1f} items/s | goal 100 items/s | {r_items / 100:.2f}x the goal")
    print(f"on-the-fly composition: {r_items:.1f} items/s | copy floor {r_copy:.1f} items/s | "
          f"{r_copy / r_items:.2f}x slower than the floor")
    print(f"on-the-fly composition: {r_items:.1f} items/s | decoding video {r_dec:.1f} items/s | "
          f"{r_items / r_dec:.1f}x faster than decoding")
    for p in tmp.iterdir():
        p.unlink()
    tmp.rmdir()


if __name__ == "__main__":
    main()
