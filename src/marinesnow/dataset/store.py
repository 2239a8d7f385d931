"""Random-access frame stores: a clip decoded once into a memory-mappable ``.npy``.

Training reads arbitrary frames (five neighbours of a random pair, cropped), so decoding
video in the loop would dominate; a ``.npy`` of shape ``(N, H, W, 3)`` uint8 opened with
``mmap_mode="r"`` is read through the page cache, by any number of DataLoader workers.
Snow masks are stored the same way (int16, see :mod:`marinesnow.masks`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..clips.video import probe, read_frames
from ..errors import UserError
from ..outputs import atomic_output


def build_frame_store(clip: str | os.PathLike, out: str | os.PathLike, expected_frames: int | None = None,
                      progress: bool = False) -> dict:
    """Decode ``clip`` into ``out`` (``.npy``, ``(N, H, W, 3)`` uint8), atomically.

    Frames are written one by one into a memory map, so memory use is one frame.
    ``expected_frames`` (e.g. the sidecar's ``frame_count``) is checked against what was
    decoded. Returns ``{"path", "frames", "width", "height", "bytes"}``.
    """
    clip, out = Path(clip), Path(out)
    info = probe(clip)
    n = expected_frames if expected_frames is not None else info.frame_count
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=n, unit="frame", desc=out.name, mininterval=1.0)
    with atomic_output(out) as tmp:
        arr = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.uint8, shape=(n, info.height, info.width, 3))
        i = 0
        try:
            for frame in read_frames(clip):
                if i >= n:
                    raise UserError(clip, f"has more than the {n} frames its sidecar lists")
                arr[i] = frame.image
                i += 1
                if bar is not None:
                    bar.update()
            if i != n:
                raise UserError(clip, f"decoded {i} frames, its sidecar lists {n}")
            arr.flush()
        finally:
            del arr
            if bar is not None:
                bar.close()
    return {"path": str(out), "frames": n, "width": info.width, "height": info.height,
            "bytes": out.stat().st_size}


def open_store(path: str | os.PathLike, dtype=None) -> np.ndarray:
    """A frame or mask store, memory-mapped read-only. Checks ``dtype`` if given."""
    path = Path(path)
    try:
        arr = np.load(path, mmap_mode="r")
    except FileNotFoundError:
        raise UserError(path, "does not exist (build it with the dataset rules)") from None
    except ValueError as err:
        raise UserError(path, f"is not a frame store ({err})") from None
    if dtype is not None and arr.dtype != np.dtype(dtype):
        raise UserError(path, f"holds {arr.dtype}, expected {np.dtype(dtype)}")
    return arr


def load_image_folder(folder: str | Path, start: int, stop: int, size: tuple[int, int]) -> np.ndarray:
    """Frames ``[start, stop)`` of an image folder (sorted by name), resized to ``size`` (w, h):
    ``(N, h, w, 3)`` uint8 RGB."""
    import cv2  # noqa: PLC0415

    files = sorted(p for p in Path(folder).iterdir() if p.suffix.lower() in (".jpg", ".jpeg", ".png"))[start:stop]
    if not files:
        raise UserError(folder, f"has no images in [{start}, {stop})")
    out = np.empty((len(files), size[1], size[0], 3), np.uint8)
    for k, f in enumerate(files):
        im = cv2.imread(str(f), cv2.IMREAD_COLOR)
        if im is None:
            raise UserError(f, "is not a readable image")
        out[k] = cv2.resize(im, size, interpolation=cv2.INTER_AREA)[:, :, ::-1]
    return out
