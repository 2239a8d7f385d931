"""Enhance whole videos with one method (:mod:`marinesnow.enhance.registry`).

:func:`enhance_video` streams any clip, recording or frame folder through a frame-window
method (:mod:`marinesnow.enhance.method`), holding only ``T`` frames, and writes a lossless FFV1
video with the same frame count, size and fps as its input, plus optionally an H.264 preview
and a few PNG stills; :func:`run_external` runs a user's command on the whole video instead.
"""

from __future__ import annotations

import contextlib
import logging
import re
import shlex
import subprocess
import time
from pathlib import Path

import cv2
import numpy as np

from ..clips.video import VideoWriter, probe, read_frames
from ..errors import UserError
from ..outputs import atomic_output, check_paths, commit, discard, temporary_path, write_json
from .keep import check_boxes, composite_video, keeping
from .method import Method, windows
from .registry import make_method, method_settings

log = logging.getLogger("marinesnow.enhance")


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


def expand_command(command: str, input: str, output: str) -> str:
    """``command`` with ``{input}`` and ``{output}`` filled in and nothing else touched (so
    ``${PWD}``, ``awk '{print $1}'`` and other braces reach the shell as written)."""
    return re.sub(r"\{(input|output)\}", lambda m: input if m.group(1) == "input" else output, command)


def run_external(command: str, source: str | Path, out: str | Path, fps=None, name: str = "external",
                 keep=()) -> dict:
    """Run a user's enhancer: ``command`` with ``{input}`` and ``{output}`` filled in.

    The command writes a video (any container PyAV reads) to a temporary name; it must have
    the input's frame count and size. A failing command is reported with its exit code and
    the end of its stderr. With ``keep`` boxes (:mod:`.keep`) the input's pixels are put back
    inside them, so ``out`` is then always FFV1.
    """
    source, out = Path(source), Path(out)
    if "{input}" not in command or "{output}" not in command:
        raise UserError(f"enhance.methods.{name}.command", "must contain {input} and {output}")
    info = probe(source, fps)
    out.parent.mkdir(parents=True, exist_ok=True)
    # with boxes to keep, the command's video is read back into the final one (whose writer takes
    # temporary_path(out) itself), so it gets a name of its own
    tmp = temporary_path(out.with_name(f"{out.stem}.{name}-raw{out.suffix}") if keep else out)
    cmd = expand_command(command, shlex.quote(str(source)), shlex.quote(str(tmp)))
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
        if keep:
            composite_video(tmp, source, out, keep, fps=fps)
        else:
            commit(tmp, out)
    finally:
        discard(tmp)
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
                     stills: int = 3, progress: bool = True, keep=None, keep_where: str = "enhance.keep") -> dict:
    """Enhance one sequence with the configured method ``name`` and write its stats JSON.

    ``keep``: ``[x, y, w, h]`` boxes that the output takes unchanged from the input (burnt-in
    overlays, :mod:`.keep`); a box outside the frame raises :class:`UserError` naming
    ``keep_where[i]`` before anything runs.
    """
    spec = dict(spec)
    if checkpoint is not None:
        spec["checkpoint"] = checkpoint
    check_paths([source, spec.get("checkpoint")], [out, stats_path, preview, stills_dir])
    spec = method_settings(name, spec)
    kind = spec["kind"]
    boxes = []
    if keep:
        info = probe(source, fps)
        boxes = check_boxes(keep, info.width, info.height, keep_where)
    if kind == "external":
        stats = run_external(spec["command"], source, out, fps=fps, name=name, keep=boxes)
        _extras(Path(out), fps, preview, stills_dir, stills)
    else:
        stats = enhance_video(source, out, keeping(make_method(name, spec), boxes), fps=fps, preview=preview,
                              stills_dir=stills_dir, stills=stills, progress=progress)
    stats.update(method=name, kind=kind, source=str(source), settings=spec, keep=[list(b) for b in boxes])
    write_json(stats_path, stats)
    return stats
