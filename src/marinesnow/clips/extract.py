"""Frame-exact, lossless clip extraction from hours-long recordings, with a sidecar JSON."""

from __future__ import annotations

import hashlib
import math
import os
from fractions import Fraction
from pathlib import Path

from ..errors import UserError
from ..outputs import check_paths, write_json
from .timecode import format_time
from .video import VideoWriter, frame_files, probe, read_frames


def source_fingerprint(path: Path) -> dict:
    """Size, mtime and the sha256 of the first MiB: enough to notice a replaced source cheaply."""
    if path.is_dir():
        files = frame_files(path)
        h = hashlib.sha256()
        for f in files:
            st = f.stat()
            h.update(f"{f.name}\0{st.st_size}\0".encode())
        return {"size": sum(f.stat().st_size for f in files), "mtime": max(f.stat().st_mtime for f in files),
                "sha256_listing": h.hexdigest()}
    st = path.stat()
    with open(path, "rb") as fh:
        head = hashlib.sha256(fh.read(1 << 20)).hexdigest()
    return {"size": st.st_size, "mtime": st.st_mtime, "sha256_first_mib": head}


def extract_clip(source: str | os.PathLike, start: Fraction, end: Fraction, out: str | os.PathLike,
                 fps: float | Fraction | str | None = None, preview: str | os.PathLike | None = None,
                 sidecar: str | os.PathLike | None = None, progress: bool = False) -> dict:
    """Cut ``[start, end)`` of a recording into a lossless FFV1 clip, plus a sidecar JSON.

    ``sidecar`` defaults to ``out`` with the suffix ``.json``. ``preview`` optionally writes
    an H.264 copy as well. Every output is written under a temporary name and renamed only
    when everything succeeded. Returns the sidecar's content.

    Raises :class:`UserError` for a missing or unreadable source, ``start >= end``, a range
    beyond the recording, or a recording that ends early (truncated).
    """
    source, out = Path(source), Path(out)
    sidecar = Path(sidecar) if sidecar is not None else out.with_suffix(".json")
    start, end = Fraction(start), Fraction(end)
    check_paths([source], [out, sidecar, preview])
    if start >= end:
        raise UserError(source, f"clip start {format_time(start)} is not before its end {format_time(end)}")
    info = probe(source, fps)
    # Half a frame of slack: a clip may end exactly where the last frame's display ends.
    if end > Fraction(info.duration) + Fraction(1, 2) / info.fps:
        raise UserError(source, f"range {format_time(start)}–{format_time(end)} is beyond the recording's "
                                f"duration {format_time(info.duration)}")
    expected = math.ceil(end * info.fps) - math.ceil(start * info.fps)

    writers = [VideoWriter(out, info.fps, "ffv1")]
    if preview is not None:
        writers.append(VideoWriter(preview, info.fps, "h264"))
    first = None
    bar = None
    closed: list[Path] = []
    try:
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=expected, unit="frame", desc=out.name, mininterval=1.0)
        for frame in read_frames(source, start, end, info.fps):
            if first is None:
                first = frame
            for w in writers:
                w.write(frame.image)
            if bar is not None:
                bar.update()
        n = writers[0].count
        # A demuxer can stop early on a damaged file without raising: compare with the header.
        if n < expected - max(1, expected // 100):
            raise UserError(source, f"ends early: {n} of {expected} frames in "
                                    f"{format_time(start)}–{format_time(end)} could be decoded (truncated or corrupt)")
        if first is None:
            raise UserError(source, f"no frames in {format_time(start)}–{format_time(end)}")
        for w in writers:
            w.close()
            closed.append(w.path)
    except BaseException:
        for w in writers:
            w._abort()
        for p in closed:  # all outputs or none
            p.unlink(missing_ok=True)
        raise
    finally:
        if bar is not None:
            bar.close()

    meta = _sidecar(source, info, start, end, first, n, out)
    try:
        write_json(sidecar, meta)
    except BaseException:
        out.unlink(missing_ok=True)
        raise
    return meta


def _sidecar(source: Path, info, start: Fraction, end: Fraction, first, n: int, out: Path) -> dict:
    """What a clip's sidecar JSON records: its source (and a fingerprint of it), exact times,
    the first frame's index and pts, the frame count, fps and size."""
    return {
        "source": str(source),
        "source_kind": info.kind,
        "source_fingerprint": source_fingerprint(source),
        "start": float(start),
        "end": float(end),
        "start_hms": format_time(start),
        "end_hms": format_time(end),
        "first_frame_index": first.index,
        "first_frame_pts": first.pts,
        "first_frame_time": float(first.time),
        "frame_count": n,
        "fps": str(info.fps),
        "fps_float": float(info.fps),
        "width": info.width,
        "height": info.height,
        "source_codec": info.codec,
        "clip": out.name,
        "clip_codec": "ffv1/bgr0",
    }
