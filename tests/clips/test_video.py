"""Video I/O: frame-exact extraction, lossless round trips, frame folders, bad input."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from fractions import Fraction
from pathlib import Path

import cv2
import numpy as np
import pytest
from conftest import pattern_frame

from marinesnow.clips import video
from marinesnow.clips.extract import extract_clip
from marinesnow.errors import UserError


def decode_all(path: Path) -> list[video.Frame]:
    """The obvious reference: decode the whole file from the start, no seeking."""
    return list(video.read_frames(path))


def test_probe_video(h264_recording):
    info = video.probe(h264_recording)
    assert (info.kind, info.width, info.height, info.fps, info.codec) == ("video", 64, 48, 10, "h264")
    assert info.frame_count == 400
    assert info.duration == pytest.approx(40.0, abs=0.11)


def test_lossless_roundtrip_odd_size(tmp_path):
    rng = np.random.default_rng(1)
    frames = rng.integers(0, 256, (9, 37, 51, 3), dtype=np.uint8)
    out = tmp_path / "rt.mkv"
    assert video.write_video(out, frames, Fraction(30000, 1001)) == 9
    back = video.read_video(out)
    assert back.dtype == np.uint8 and np.array_equal(back, frames)
    info = video.probe(out)
    assert info.codec == "ffv1" and info.fps == Fraction(30000, 1001) and info.frame_count == 9


@pytest.mark.parametrize("start,end", [
    ("00:00:07.300", "00:00:12.000"),   # between the keyframes at 6 s and 12 s
    ("00:00:13.150", "00:00:19.950"),   # not on the frame grid: first frame is 13.2 s
    (0, 3),                             # from the very start
    ("00:00:35.500", "00:00:40.000"),   # up to the end of the recording
])
def test_extraction_is_frame_exact(h264_recording, tmp_path, start, end):
    from marinesnow.clips.timecode import parse_time

    s, e = parse_time(start), parse_time(end)
    ref = [f for f in decode_all(h264_recording) if s <= f.time < e]
    out = tmp_path / "clip.mkv"
    meta = extract_clip(h264_recording, s, e, out, preview=tmp_path / "clip.mp4")
    clip = video.read_video(out)
    assert len(clip) == len(ref) == meta["frame_count"]
    for got, want in zip(clip, ref):
        assert np.array_equal(got, want.image)
    assert meta["first_frame_index"] == ref[0].index
    assert meta["first_frame_pts"] == ref[0].pts
    assert meta["first_frame_time"] == pytest.approx(float(ref[0].time))
    side = json.loads((tmp_path / "clip.json").read_text())
    assert side == meta
    assert side["source_fingerprint"]["size"] == h264_recording.stat().st_size
    assert video.probe(tmp_path / "clip.mp4").frame_count == len(ref)


def test_seek_does_not_decode_from_the_start(h264_recording):
    # A 1 s range at 31 s: at most one GOP (6 s = 60 frames) plus the range is decoded.
    stats = {}
    frames = list(video.read_frames(h264_recording, Fraction(31), Fraction(32), stats=stats))
    assert [f.index for f in frames] == list(range(310, 320))
    assert stats["decoded"] <= 60 + 10 + 8
    full = {}
    list(video.read_frames(h264_recording, Fraction(0), Fraction(32), stats=full))
    assert full["decoded"] >= 320 > stats["decoded"] * 3


def test_frame_folder_recording(tmp_path):
    folder = tmp_path / "frames"
    folder.mkdir()
    frames = [pattern_frame(i, 30, 40) for i in range(25)]
    for i, f in enumerate(frames):
        cv2.imwrite(str(folder / f"img_{i:04d}.png"), f[:, :, ::-1])
    (folder / "notes.txt").write_text("not a frame")
    info = video.probe(folder, fps=5)
    assert (info.kind, info.frame_count, info.width, info.height, info.duration) == ("frames", 25, 40, 30, 5.0)
    meta = extract_clip(folder, Fraction(7, 5), Fraction(3), tmp_path / "c.mkv", fps=5)
    clip = video.read_video(tmp_path / "c.mkv")
    assert meta["first_frame_index"] == 7 and len(clip) == 8  # frames 7..14 (1.4 s <= t < 3 s)
    assert all(np.array_equal(a, b) for a, b in zip(clip, frames[7:15]))


def test_subvo_frame_folder(subvo, tmp_path):
    images = subvo / "images"
    files = sorted(images.glob("*.jpg"))
    meta = extract_clip(images, Fraction(10), Fraction(20), tmp_path / "subvo.mkv", fps=1)
    clip = video.read_video(tmp_path / "subvo.mkv")
    assert meta["frame_count"] == 10 and meta["width"] == 1280 and meta["height"] == 720
    for k, got in enumerate(clip):
        want = cv2.imread(str(files[10 + k]))[:, :, ::-1]
        assert np.array_equal(got, want)


# ----------------------------------------------------------------------------- bad input


def _outputs(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.fixture
def good_mkv(tmp_path) -> Path:
    rng = np.random.default_rng(2)
    path = tmp_path / "src" / "good.mkv"
    video.write_video(path, rng.integers(0, 256, (60, 48, 64, 3), dtype=np.uint8), 10)
    return path


def _damaged(good: Path, kind: str) -> Path:
    data = bytearray(good.read_bytes())
    out = good.with_name(f"{kind}.mkv")
    if kind == "truncated":
        data = data[: len(data) // 2]
    elif kind == "corrupt":
        rng = np.random.default_rng(3)
        i = len(data) // 3
        data[i:i + 2000] = rng.integers(0, 256, 2000, dtype=np.uint8).tobytes()
    elif kind == "garbage":
        data = bytearray(np.random.default_rng(4).integers(0, 256, 5000, dtype=np.uint8).tobytes())
    elif kind == "empty":
        data = bytearray()
    out.write_bytes(bytes(data))
    return out


@pytest.mark.parametrize("kind,words", [
    ("truncated", r"ends early|ended prematurely"), ("corrupt", "corrupt near"), ("garbage", "cannot be read as video"),
    ("empty", "cannot be read as video"),
])
def test_damaged_video_is_reported(good_mkv, tmp_path, kind, words):
    src = _damaged(good_mkv, kind)
    out_dir = tmp_path / "out"
    with pytest.raises(UserError) as err:
        extract_clip(src, Fraction(0), Fraction(6), out_dir / "c.mkv", preview=out_dir / "c.mp4")
    msg = str(err.value)
    assert str(src) in msg and re.search(words, msg) and "\n" not in msg
    assert not out_dir.exists() or _outputs(out_dir) == []


@pytest.mark.parametrize("start,end,words", [
    (3, 3, "is not before its end"), (5, 2, "is not before its end"), (4, 9, "beyond the recording"),
    (7, 8, "beyond the recording"),
])
def test_bad_range_is_reported(good_mkv, tmp_path, start, end, words):
    with pytest.raises(UserError, match=words) as err:
        extract_clip(good_mkv, Fraction(start), Fraction(end), tmp_path / "o" / "c.mkv")
    assert str(good_mkv) in str(err.value)
    assert not (tmp_path / "o").exists() or _outputs(tmp_path / "o") == []


def test_missing_file_and_folder_problems(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        extract_clip(tmp_path / "nope.mp4", Fraction(0), Fraction(1), tmp_path / "c.mkv")
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(UserError, match="holds no frames"):
        extract_clip(empty, Fraction(0), Fraction(1), tmp_path / "c.mkv", fps=5)
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    cv2.imwrite(str(mixed / "a.png"), pattern_frame(0, 30, 40))
    cv2.imwrite(str(mixed / "b.png"), pattern_frame(1, 32, 40))
    with pytest.raises(UserError, match=r"b\.png: is 40x32 but the folder's frames are 40x30"):
        extract_clip(mixed, Fraction(0), Fraction(1), tmp_path / "c.mkv", fps=2)
    with pytest.raises(UserError, match="needs an fps"):
        video.probe(mixed)
    assert _outputs(tmp_path) == ["empty", "mixed"]


def test_cli_reports_one_line_and_exit_2(good_mkv, tmp_path):
    out = tmp_path / "cli.mkv"
    cmd = [sys.executable, "-m", "marinesnow.cli", "extract", str(good_mkv), "--start", "00:00:04",
           "--end", "00:00:09", "--out", str(out), "-q"]
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().count("\n") == 0 and "beyond the recording" in r.stderr
    assert not out.exists()
    cmd[8] = "00:00:05.5"  # end within the 6 s recording: [4, 5.5) s
    r = subprocess.run(cmd, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert video.probe(out).frame_count == 15 and out.with_suffix(".json").exists()


def test_rerun_is_byte_identical(h264_recording, tmp_path):
    a = extract_clip(h264_recording, Fraction(7), Fraction(9), tmp_path / "a.mkv")
    b = extract_clip(h264_recording, Fraction(7), Fraction(9), tmp_path / "b.mkv")
    assert (tmp_path / "a.mkv").read_bytes() == (tmp_path / "b.mkv").read_bytes()
    assert {k: v for k, v in a.items() if k != "clip"} == {k: v for k, v in b.items() if k != "clip"}
