"""Video I/O on PyAV: probe, frame-exact reads by time range, lossless writes.

A *recording* is either a video file (MP4/MOV/MKV/…) or a folder of image frames
(sorted by file name, at an ``fps`` the caller supplies). Both behave the same here:
frame ``i`` has the timestamp ``t_i`` (seconds from the first frame) and a time range
``[start, end)`` selects exactly the frames with ``start <= t_i < end``.

Frames are ``numpy.ndarray`` of shape ``(H, W, 3)``, dtype ``uint8``, RGB.

Reads of a range in a video file seek to the keyframe at or before ``start`` and decode
forward, dropping the frames before ``start`` (never ``any_frame=True``, which would
return a broken, non-keyframe-based picture). Cost therefore depends on the clip length
and the keyframe interval, not on where in an hours-long recording the clip lies.

Clips are written as FFV1 in Matroska with the ``bgr0`` pixel format (8-bit RGB, coded
with FFV1's reversible colour transform), so the round trip of RGB frames is bit-exact.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
from collections.abc import Iterable, Iterator
from dataclasses import asdict, dataclass
from fractions import Fraction
from pathlib import Path

import av
import numpy as np

from ..errors import UserError
from ..outputs import commit, discard, temporary_path

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")
_CONTAINER_FORMATS = {".mkv": "matroska", ".mp4": "mp4", ".mov": "mov", ".avi": "avi"}
# FFmpeg's own messages: errors are captured while decoding (a decoder that conceals damage,
# e.g. FFV1's "slice CRC mismatch", only says so in its log) and reported as one line.
av.logging.set_level(av.logging.ERROR)
# ... and never printed by themselves ("moov atom not found" on stderr before our one line):
# PyAV hands them to Python's logging under "libav", whose last-resort handler is stderr.
logging.getLogger("libav").addHandler(logging.NullHandler())
logging.getLogger("libav").propagate = False
_AV_ERROR = 16  # AV_LOG_ERROR


@dataclass(frozen=True)
class VideoInfo:
    """What :func:`probe` learns about a recording.

    ``fps`` is exact (a Fraction); ``duration`` is in seconds: the span that the frames
    cover, ``frame_count / fps`` for constant frame rate.
    """

    path: str
    kind: str  # "video" or "frames"
    width: int
    height: int
    fps: Fraction
    frame_count: int
    duration: float
    codec: str

    def to_json(self) -> dict:
        d = asdict(self)
        d["fps"] = str(self.fps)
        return d


@dataclass(frozen=True)
class Frame:
    """One decoded frame: its index in the recording, its time and pts, the RGB image."""

    index: int
    time: Fraction
    pts: int
    image: np.ndarray


# --------------------------------------------------------------------------- helpers


def _as_fraction_fps(fps: float | Fraction | str | None, where: object) -> Fraction:
    if fps is None:
        raise UserError(where, "a folder of frames needs an fps (set 'fps' for this recording)")
    try:
        f = Fraction(str(fps)) if not isinstance(fps, Fraction) else fps
    except (ValueError, OverflowError, ZeroDivisionError):
        raise UserError(where, f"fps must be a positive number, got {fps}") from None
    if f <= 0:
        raise UserError(where, f"fps must be positive, got {fps}")
    return f.limit_denominator(1001 * 1000)


def frame_files(folder: Path) -> list[Path]:
    """The image files of a frame folder, in name order."""
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)


def _open_video(path: Path):
    try:
        container = av.open(str(path))
    except (av.error.FFmpegError, OSError) as err:
        raise UserError(path, f"cannot be read as video ({_reason(err)})") from None
    if not container.streams.video:
        container.close()
        raise UserError(path, "has no video stream")
    return container


def _reason(err: BaseException) -> str:
    text = getattr(err, "strerror", None) or str(err)
    return text.split(": '")[0].strip() or type(err).__name__


def _stream_origin(stream) -> int:
    return stream.start_time if stream.start_time is not None else 0


# --------------------------------------------------------------------------- probe


def probe(path: str | os.PathLike, fps: float | Fraction | str | None = None) -> VideoInfo:
    """Duration, fps, frame count, size and codec of a video file or a frame folder.

    For a frame folder ``fps`` is required and every image must have the same size.
    For a video ``fps`` is ignored (the stream's average rate is used).
    Raises :class:`UserError` naming the path for anything unreadable.
    """
    path = Path(path)
    if not path.exists():
        raise UserError(path, "does not exist")
    if path.is_dir():
        return _probe_folder(path, _as_fraction_fps(fps, path))
    container = _open_video(path)
    with container:
        stream = container.streams.video[0]
        rate = stream.average_rate or stream.guessed_rate or stream.base_rate
        if not rate:
            raise UserError(path, "has no frame rate")
        rate = Fraction(rate)
        if stream.duration is not None:
            duration = float(stream.duration * stream.time_base)
        elif container.duration is not None:
            duration = container.duration / av.time_base
        else:
            raise UserError(path, "has no duration in its header (truncated or still being written?)")
        frames = stream.frames or round(duration * rate)
        width, height = stream.codec_context.width, stream.codec_context.height
        if not width or not height:
            raise UserError(path, "has a video stream without a frame size")
        return VideoInfo(str(path), "video", width, height, rate, int(frames), duration,
                         stream.codec_context.name)


def _probe_folder(folder: Path, fps: Fraction) -> VideoInfo:
    from PIL import Image  # header-only reads: sizes without decoding pixels

    files = frame_files(folder)
    if not files:
        raise UserError(folder, f"holds no frames (looked for {', '.join(IMAGE_SUFFIXES)})")
    size = None
    for f in files:
        try:
            with Image.open(f) as im:
                this = im.size
        except Exception as err:  # PIL raises many types for broken files
            raise UserError(f, f"is not a readable image ({type(err).__name__})") from None
        if size is None:
            size = this
        elif this != size:
            raise UserError(f, f"is {this[0]}x{this[1]} but the folder's frames are "
                               f"{size[0]}x{size[1]}: frames of one recording must share a size")
    n = len(files)
    return VideoInfo(str(folder), "frames", size[0], size[1], fps, n, float(n / fps),
                     Path(files[0]).suffix.lower().lstrip("."))


# --------------------------------------------------------------------------- read


def read_frames(path: str | os.PathLike, start: Fraction | float | None = None,
                end: Fraction | float | None = None,
                fps: float | Fraction | str | None = None,
                stats: dict | None = None) -> Iterator[Frame]:
    """Frames with ``start <= t < end`` (seconds from the first frame), in order.

    ``None`` means the beginning / the end of the recording. A video is seeked to the
    keyframe at or before ``start`` and decoded forward; a frame folder reads only the
    files in range. ``stats``, if given, receives ``decoded``: the number of frames the
    decoder produced (wanted or dropped), which shows the cost of a seek.
    Raises :class:`UserError` for unreadable or corrupt input.
    """
    path = Path(path)
    start = Fraction(0) if start is None else Fraction(start)
    end = None if end is None else Fraction(end)
    if not path.exists():
        raise UserError(path, "does not exist")
    if path.is_dir():
        yield from _read_folder(path, start, end, _as_fraction_fps(fps, path), stats)
    else:
        yield from _read_video(path, start, end, stats)


def _read_folder(folder: Path, start: Fraction, end: Fraction | None, fps: Fraction,
                 stats: dict | None) -> Iterator[Frame]:
    import cv2

    files = frame_files(folder)
    if not files:
        raise UserError(folder, "holds no frames")
    first = math.ceil(start * fps)
    last = len(files) if end is None else min(len(files), math.ceil(end * fps))
    shape = None
    for i in range(first, last):
        img = cv2.imread(str(files[i]), cv2.IMREAD_COLOR)
        if stats is not None:
            stats["decoded"] = stats.get("decoded", 0) + 1
        if img is None:
            raise UserError(files[i], "is not a readable image")
        if shape is None:
            shape = img.shape
        elif img.shape != shape:
            raise UserError(files[i], f"is {img.shape[1]}x{img.shape[0]} but earlier frames are "
                                      f"{shape[1]}x{shape[0]}: frames of one recording must share a size")
        yield Frame(i, Fraction(i) / fps, i, np.ascontiguousarray(img[:, :, ::-1]))


def _read_video(path: Path, start: Fraction, end: Fraction | None, stats: dict | None) -> Iterator[Frame]:
    container = _open_video(path)
    with container:
        stream = container.streams.video[0]
        stream.thread_type = "AUTO"
        tb = stream.time_base
        origin = _stream_origin(stream)
        rate = Fraction(stream.average_rate or stream.guessed_rate or 1)
        target = origin + math.floor(start / tb)  # pts of the first wanted frame, or less
        margin = Fraction(0)
        while True:
            if start > 0:
                seek_to = max(origin, target - math.ceil(margin / tb))
                container.seek(seek_to, stream=stream, backward=True, any_frame=False)
            frames = _decode(container, stream, path, stats)
            first = next(frames, None)
            # Some demuxers land after the target (an index that is coarse or keyed on dts):
            # then step further back, doubling, until the first decoded frame is not late.
            if first is None or start == 0 or first.pts <= target or margin > 3600 \
                    or target - math.ceil(margin / tb) <= origin:
                break
            margin = max(Fraction(1), margin * 2)
        if first is None:
            return
        for frame in _chain(first, frames):
            if frame.pts is None:
                raise UserError(path, "has a frame without a timestamp; remux it (ffmpeg -i IN -c copy OUT.mkv)")
            t = (frame.pts - origin) * tb
            if t < start:
                continue
            if end is not None and t >= end:
                break
            try:
                image = frame.to_ndarray(format="rgb24")
            except (av.error.FFmpegError, ValueError) as err:
                raise UserError(path, f"frame at {float(t):.3f} s cannot be converted ({_reason(err)})") from None
            yield Frame(round(t * rate), t, frame.pts, image)


def _chain(first, rest):
    yield first
    yield from rest


def _decode(container, stream, path: Path, stats: dict | None):
    try:
        with av.logging.Capture(local=False) as messages:
            for packet in container.demux(stream):
                for frame in packet.decode():
                    if stats is not None:
                        stats["decoded"] = stats.get("decoded", 0) + 1
                    errors = [m for m in messages if m[0] <= _AV_ERROR]
                    if errors:
                        at = float(frame.pts * stream.time_base) if frame.pts is not None else float("nan")
                        raise UserError(path, f"is corrupt near {at:.3f} s "
                                              f"({errors[0][1]}: {errors[0][2].strip()})")
                    yield frame
    except av.error.FFmpegError as err:
        raise UserError(path, f"is corrupt: decoding failed ({_reason(err)})") from None


def read_video(path: str | os.PathLike, start=None, end=None, fps=None) -> np.ndarray:
    """All frames of a range as one ``(N, H, W, 3)`` uint8 array (small clips only)."""
    frames = [f.image for f in read_frames(path, start, end, fps)]
    if not frames:
        raise UserError(path, "no frames in the requested range")
    return np.stack(frames)


# --------------------------------------------------------------------------- write


class VideoWriter:
    """Write RGB frames to a video, atomically (temporary name, renamed on :meth:`close`).

    ``codec="ffv1"`` (default) is lossless planar RGB in Matroska; ``codec="h264"`` is a
    small ``yuv420p`` preview (odd sizes are cropped by one pixel to the even size H.264 needs).
    Use as a context manager: on an exception nothing is left at ``path``.
    """

    def __init__(self, path: str | os.PathLike, fps: Fraction | float, codec: str = "ffv1",
                 crf: int = 20, gop: int | None = None, threads: int | None = None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = temporary_path(self.path)
        self.fps = Fraction(str(fps)).limit_denominator(1001 * 1000)
        self.codec = codec
        self.crf = crf
        self.gop = gop  # h264: keyframe interval (None: the encoder's default)
        self.threads = threads  # encoder threads (None: automatic); 1 gives byte-identical H.264
        fmt = _CONTAINER_FORMATS.get(self.path.suffix.lower())
        if fmt is None:
            raise UserError(self.path, f"unknown video suffix (use one of {', '.join(_CONTAINER_FORMATS)})")
        try:
            self._container = av.open(str(self.tmp), mode="w", format=fmt)
        except (av.error.FFmpegError, OSError) as err:
            discard(self.tmp)
            raise UserError(self.path, f"cannot be written ({_reason(err)})") from None
        # Reproducible files: without it Matroska writes random segment UIDs, so a rerun
        # with the same inputs would not be byte-identical.
        self._container.flags |= av.container.Flags.bitexact.value
        self._stream = None
        self.count = 0

    def _open_stream(self, height: int, width: int) -> None:
        if self.codec == "ffv1":
            s = self._container.add_stream("ffv1", rate=self.fps,
                                           options={"level": "3", "slicecrc": "1", "g": "1"})
            s.pix_fmt = "bgr0"  # FFV1 codes 8-bit RGB as bgr0 (reversible colour transform, lossless)
            s.width, s.height = width, height
        elif self.codec == "h264":
            opts = {"crf": str(self.crf), "preset": "veryfast"}
            if self.gop:
                opts["g"] = str(int(self.gop))
            s = self._container.add_stream("libx264", rate=self.fps, options=opts)
            s.pix_fmt = "yuv420p"
            s.width, s.height = width - width % 2, height - height % 2
        else:
            raise ValueError(f"codec must be 'ffv1' or 'h264', got {self.codec!r}")
        s.thread_type = "AUTO"
        if self.threads:
            s.codec_context.thread_count = int(self.threads)
        s.codec_context.time_base = Fraction(1) / self.fps
        self._stream = s

    def write(self, image: np.ndarray) -> None:
        """Append one ``(H, W, 3)`` uint8 RGB frame."""
        if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
            raise ValueError(f"frames must be (H, W, 3) uint8, got {image.shape} {image.dtype}")
        if self._stream is None:
            self._open_stream(*image.shape[:2])
        if self.codec == "h264":
            image = image[: self._stream.height, : self._stream.width]
        elif image.shape[:2] != (self._stream.height, self._stream.width):
            raise ValueError(f"frame {self.count} is {image.shape[1]}x{image.shape[0]}, "
                             f"the video is {self._stream.width}x{self._stream.height}")
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="rgb24")
        frame.pts = self.count
        frame.time_base = self._stream.codec_context.time_base
        try:
            for packet in self._stream.encode(frame):
                self._container.mux(packet)
        except (av.error.FFmpegError, OSError) as err:  # e.g. a full disk
            self._abort()
            raise UserError(self.path, f"cannot be written ({_reason(err)})") from None
        self.count += 1

    def close(self) -> None:
        """Flush, close and rename into place."""
        if self._stream is None:
            self._abort()
            raise ValueError(f"{self.path}: no frames were written")
        try:
            for packet in self._stream.encode():
                self._container.mux(packet)
            self._container.close()
        except (av.error.FFmpegError, OSError) as err:
            self._abort()
            raise UserError(self.path, f"cannot be written ({_reason(err)})") from None
        commit(self.tmp, self.path)

    def _abort(self) -> None:
        with contextlib.suppress(Exception):
            self._container.close()
        discard(self.tmp)

    def __enter__(self) -> VideoWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self._abort()


def write_video(path: str | os.PathLike, frames: Iterable[np.ndarray], fps: Fraction | float,
                codec: str = "ffv1") -> int:
    """Write RGB frames to ``path`` (atomically); return the number of frames."""
    with VideoWriter(path, fps, codec) as w:
        for image in frames:
            w.write(image)
    return w.count
