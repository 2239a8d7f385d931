"""Enhance whole videos with one of several methods behind one interface.

A *method* maps a window of ``T`` consecutive frames ``(T, H, W, 3)`` uint8 RGB, centred on
the frame being enhanced, to that frame's enhanced ``(H, W, 3)`` uint8 image. Windows at the
ends of a video are completed by reflection (frame ``-1`` is frame ``1``, frame ``N`` is frame
``N-2``). :func:`enhance_video` streams any clip, recording or frame folder through a method,
holding only ``T`` frames, and writes a lossless FFV1 video with the same frame count, size
and fps as its input, plus optionally an H.264 preview and a few PNG stills.

Methods (``kind`` in the config): ``none``, ``median_spatial``, ``median_adaptive``,
``median_temporal``, ``model`` (a BVI-Mamba checkpoint, run tile by tile) and ``external``
(any command, for enhancers such as BEM that we do not ship).
"""

from __future__ import annotations

import collections
import contextlib
import logging
import shlex
import subprocess
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from . import baselines
from .errors import UserError
from .video import VideoWriter, atomic_output, probe, read_frames, temporary_path

log = logging.getLogger("marinesnow.enhance")


@dataclass
class Method:
    """A frame-window → frame function and the window length it needs.

    ``indexed`` methods also take the window's frame indices (``fn(window, indices)``, as
    :func:`windows` gives them with ``indices=True``), so that they can reuse what they computed
    of a frame in an earlier window; called without indices they work window by window.
    """

    name: str
    window: int
    fn: Callable[..., np.ndarray]
    indexed: bool = False

    def __call__(self, window: np.ndarray, indices=None) -> np.ndarray:
        return self.fn(window, indices) if self.indexed else self.fn(window)


def reflect_index(i: int, n: int) -> int:
    """Index ``i`` of a sequence of length ``n``, reflected at the ends (no edge repeat)."""
    if n == 1:
        return 0
    period = 2 * (n - 1)
    i = i % period
    return i if i < n else period - i


def windows(frames: Iterator[np.ndarray], t: int, indices: bool = False) -> Iterator[np.ndarray]:
    """Yield, for every frame of the stream, the ``(t, H, W, 3)`` window centred on it
    (with ``indices``: ``(frame indices, window)`` pairs).

    Holds at most ``t`` frames. The ends are completed by :func:`reflect_index`.
    """
    if t % 2 != 1:
        raise ValueError(f"window length must be odd, got {t}")
    r = t // 2
    buf: collections.OrderedDict[int, np.ndarray] = collections.OrderedDict()
    n = 0
    next_out = 0

    def emit(total: int | None):
        nonlocal next_out
        idx = [reflect_index(next_out + d, total) if total is not None else next_out + d
               for d in range(-r, r + 1)]
        if total is None:
            idx = [abs(j) for j in idx]  # only the start can reflect before the end is known
        win = np.stack([buf[j] for j in idx])
        next_out += 1
        while buf and next(iter(buf)) < next_out - r:
            buf.popitem(last=False)
        return (idx, win) if indices else win

    for frame in frames:
        buf[n] = frame
        n += 1
        while next_out + r < n:
            yield emit(None)
    while next_out < n:
        yield emit(n)


# ----------------------------------------------------------------------------- methods


def _none(window: np.ndarray) -> np.ndarray:
    return window[len(window) // 2]


def make_method(name: str, spec: dict) -> Method:
    """Build the method ``name`` from its config entry (``kind`` defaults to the name)."""
    kind = spec.get("kind", name)
    if kind == "none":
        return Method(name, 1, _none)
    if kind == "median_spatial":
        k = int(spec.get("k", 3))
        return Method(name, 1, lambda w: baselines.median_spatial(w[0], k))
    if kind == "median_adaptive":
        max_k = int(spec.get("max_k", 7))
        return Method(name, 1, lambda w: baselines.median_adaptive(w[0], max_k))
    if kind == "median_temporal":
        k, t = int(spec.get("k", 3)), int(spec.get("frames", 3))
        return Method(name, t, lambda w: baselines.median_temporal(w, k))
    if kind == "model":
        from .tiling import model_method

        return model_method(name, spec)
    raise UserError(f"enhance.methods.{name}", f"unknown kind {kind!r} (none, median_spatial, "
                                               f"median_adaptive, median_temporal, model, external)")


# ----------------------------------------------------------------------------- videos


def _stills_at(n: int, count: int) -> list[int]:
    return sorted({round(i * (n - 1) / max(1, count - 1)) for i in range(count)}) if n else []


def enhance_video(source: str | Path, out: str | Path, method: Method, fps=None,
                  preview: str | Path | None = None, stills_dir: str | Path | None = None,
                  stills: int = 3, progress: bool = True) -> dict:
    """Run ``method`` over every frame of ``source``; write ``out`` (FFV1) and the extras.

    Returns ``{"frames", "width", "height", "fps", "seconds", "fps_processed"}``. Outputs are
    written under temporary names and renamed only when all of them succeeded.
    """
    source, out = Path(source), Path(out)
    info = probe(source, fps)
    keep = set(_stills_at(info.frame_count, stills)) if stills_dir else set()
    picked: dict[int, np.ndarray] = {}
    writers = [VideoWriter(out, info.fps)]
    if preview is not None:
        writers.append(VideoWriter(preview, info.fps, "h264"))
    bar = None
    t0 = time.perf_counter()
    try:
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=info.frame_count, unit="frame", desc=f"{method.name} {source.name}", mininterval=1.0)
        frames = (f.image for f in read_frames(source, fps=info.fps))
        for i, (idx, win) in enumerate(windows(frames, method.window, indices=True)):
            result = method(win, idx)
            if result.shape != win.shape[1:] or result.dtype != np.uint8:
                raise UserError(f"method {method.name}", f"returned {result.shape} {result.dtype}, "
                                                         f"expected {win.shape[1:]} uint8")
            for w in writers:
                w.write(result)
            if i in keep:
                picked[i] = result
            if bar is not None:
                bar.update()
        n = writers[0].count
        if n == 0:
            raise UserError(source, "has no frames")
        closed = []
        try:
            for w in writers:
                w.close()
                closed.append(w.path)
        except BaseException:
            for p in closed:
                p.unlink(missing_ok=True)
            raise
    except BaseException:
        for w in writers:
            w._abort()
        raise
    finally:
        if bar is not None:
            bar.close()
    seconds = time.perf_counter() - t0
    if stills_dir is not None:
        _write_stills(Path(stills_dir), picked)
    log.info("%s: %d frames %dx%d with %s in %.1f s (%.2f fps)", out, n, info.width, info.height,
             method.name, seconds, n / seconds)
    return {"frames": n, "width": info.width, "height": info.height, "fps": str(info.fps),
            "seconds": seconds, "fps_processed": n / seconds}


def _write_stills(folder: Path, picked: dict[int, np.ndarray]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    for i, image in picked.items():
        with atomic_output(folder / f"frame_{i:06d}.png") as tmp:
            if not cv2.imwrite(str(tmp), image[:, :, ::-1]):
                raise UserError(folder, "PNG stills could not be written")


def run_external(command: str, source: str | Path, out: str | Path, fps=None, name: str = "external") -> dict:
    """Run a user's enhancer: ``command`` with ``{input}`` and ``{output}`` filled in.

    The command writes a video (any container PyAV reads) to a temporary name; it must have
    the input's frame count and size. A failing command is reported with its exit code and
    the end of its stderr.
    """
    source, out = Path(source), Path(out)
    if "{input}" not in command or "{output}" not in command:
        raise UserError(f"enhance.methods.{name}.command", "must contain {input} and {output}")
    info = probe(source, fps)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_path(out)
    cmd = command.format(input=shlex.quote(str(source)), output=shlex.quote(str(tmp)))
    t0 = time.perf_counter()
    try:
        r = subprocess.run(cmd, shell=True, capture_output=True, text=True)
        if r.returncode != 0:
            tail = " | ".join((r.stderr or "").strip().splitlines()[-3:]) or "no stderr"
            raise UserError(f"method {name}", f"command exited with status {r.returncode}: {tail}")
        if not tmp.exists():
            raise UserError(f"method {name}", f"command succeeded but wrote no {tmp.name}")
        got = probe(tmp)
        if (got.frame_count, got.width, got.height) != (info.frame_count, info.width, info.height):
            raise UserError(f"method {name}", f"output has {got.frame_count} frames {got.width}x{got.height}, "
                                              f"input {info.frame_count} frames {info.width}x{info.height}")
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
    seconds = time.perf_counter() - t0
    return {"frames": info.frame_count, "width": info.width, "height": info.height, "fps": str(info.fps),
            "seconds": seconds, "fps_processed": info.frame_count / seconds}


def _extras(video_path: Path, fps, preview: str | Path | None, stills_dir: str | Path | None,
            stills: int) -> None:
    """H.264 preview and PNG stills of a finished video (for methods that wrote it themselves)."""
    info = probe(video_path, fps)
    keep = set(_stills_at(info.frame_count, stills)) if stills_dir else set()
    picked = {}
    with contextlib.ExitStack() as stack:
        w = stack.enter_context(VideoWriter(preview, info.fps, "h264")) if preview is not None else None
        for f in read_frames(video_path):
            if w is not None:
                w.write(f.image)
            if f.index in keep:
                picked[f.index] = f.image
    if stills_dir is not None:
        _write_stills(Path(stills_dir), picked)


def enhance_sequence(name: str, spec: dict, source: str | Path, out: str | Path, stats_path: str | Path,
                     checkpoint: str | None = None, fps=None, preview=None, stills_dir=None,
                     stills: int = 3, progress: bool = True) -> dict:
    """Enhance one sequence with the configured method ``name`` and write its stats JSON."""
    from .video import write_json

    spec = dict(spec)
    kind = spec.get("kind", name)
    if checkpoint is not None:
        spec["checkpoint"] = checkpoint
    if kind == "external":
        if "command" not in spec:
            raise UserError(f"enhance.methods.{name}", "an external method needs 'command'")
        stats = run_external(spec["command"], source, out, fps=fps, name=name)
        _extras(Path(out), fps, preview, stills_dir, stills)
    else:
        stats = enhance_video(source, out, make_method(name, spec), fps=fps, preview=preview,
                              stills_dir=stills_dir, stills=stills, progress=progress)
    stats.update(method=name, kind=kind, source=str(source), settings=spec)
    write_json(stats_path, stats)
    return stats
