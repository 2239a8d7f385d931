"""Clip extraction from an hours-long recording: cost vs position, and vs the ffmpeg CLI.

Generates (once, cached under build/bench/) a 1-hour H.264 recording at low resolution with
a keyframe every 6 s, then times, interleaved and repeated (median of --repeat runs):
  * extracting a 60 s clip at minute 55 vs at minute 0 (goal <= 1.3: seeking, not decoding
    the 55 minutes before);
  * our extraction (decode + lossless FFV1 write) vs `ffmpeg -ss S -t 60 -i IN -f null -`
    decoding the same span (goal <= 1.2). FFV1 encoding costs several times an H.264 decode,
    so two fairer pairs follow: our decode to RGB vs ffmpeg's decode to rgb24, and our
    extraction vs ffmpeg doing the same job (decode + `-c:v ffv1 -pix_fmt bgr0` to a file).
Prints one line per figure last: figure, peer, ratio.

    .venv/bin/python bench/bench_extract.py [--repeat 5] [--size 320x180] [--fps 10]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import tempfile
import time
from fractions import Fraction
from pathlib import Path

import imageio_ffmpeg

from marinesnow.clips.extract import extract_clip
from marinesnow.clips.video import probe, read_frames

FFMPEG = imageio_ffmpeg.get_ffmpeg_exe()


def make_recording(path: Path, size: str, fps: int, seconds: int, gop_s: int) -> Path:
    if path.exists():
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.mp4")
    g = gop_s * fps
    subprocess.run([FFMPEG, "-v", "error", "-y", "-f", "lavfi", "-i", f"testsrc2=size={size}:rate={fps}",
                    "-t", str(seconds), "-c:v", "libx264", "-preset", "ultrafast", "-pix_fmt", "yuv420p",
                    "-g", str(g), "-keyint_min", str(g), "-sc_threshold", "0", str(tmp)], check=True)
    tmp.rename(path)
    return path


def timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--size", default="320x180")
    ap.add_argument("--fps", type=int, default=10)
    ap.add_argument("--hours", type=float, default=1.0)
    args = ap.parse_args()
    seconds = int(args.hours * 3600)
    src = make_recording(Path("build/bench") / f"long_{args.size}_{args.fps}fps_{seconds}s.mp4",
                         args.size, args.fps, seconds, gop_s=6)
    info = probe(src)
    print(f"recording: {src} {info.width}x{info.height} {float(info.fps):g} fps, "
          f"{info.duration / 60:.1f} min, {info.frame_count} frames, keyframe every 6 s")
    late = Fraction(55 * 60) + Fraction(3, 10)  # between keyframes on purpose
    early = Fraction(3, 10)
    span = 60
    runs = {k: [] for k in ("ours@0", "ours@55", "ffmpeg-decode@55", "ffmpeg-ffv1@55", "ours-read@55",
                            "ffmpeg-rgb@55")}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "clip.mkv"
        for _ in range(args.repeat):
            runs["ours@0"].append(timed(lambda: extract_clip(src, early, early + span, out)))
            runs["ours@55"].append(timed(lambda: extract_clip(src, late, late + span, out)))
            runs["ffmpeg-decode@55"].append(timed(lambda: subprocess.run(
                [FFMPEG, "-v", "error", "-ss", str(float(late)), "-t", str(span), "-i", str(src),
                 "-f", "null", "-"], check=True)))
            runs["ours-read@55"].append(timed(lambda: sum(1 for _ in read_frames(src, late, late + span))))
            runs["ffmpeg-rgb@55"].append(timed(lambda: subprocess.run(
                [FFMPEG, "-v", "error", "-ss", str(float(late)), "-t", str(span), "-i", str(src),
                 "-pix_fmt", "rgb24", "-f", "null", "-"], check=True)))
            runs["ffmpeg-ffv1@55"].append(timed(lambda: subprocess.run(
                [FFMPEG, "-v", "error", "-y", "-ss", str(float(late)), "-t", str(span), "-i", str(src),
                 "-c:v", "ffv1", "-pix_fmt", "bgr0", str(Path(tmp) / "ff.mkv")], check=True)))
    med = {k: statistics.median(v) for k, v in runs.items()}
    for k, v in runs.items():
        print(f"  {k:18s} median {med[k]:.3f} s  runs {', '.join(f'{x:.3f}' for x in v)}")
    print(f"extract 60 s at minute 55: {med['ours@55']:.3f} s | at minute 0: {med['ours@0']:.3f} s | "
          f"ratio {med['ours@55'] / med['ours@0']:.2f} (goal <= 1.3)")
    print(f"extract 60 s at minute 55: {med['ours@55']:.3f} s | ffmpeg decode of the span: "
          f"{med['ffmpeg-decode@55']:.3f} s | ratio {med['ours@55'] / med['ffmpeg-decode@55']:.2f} (goal <= 1.2)")
    print(f"decode 60 s to RGB at minute 55: {med['ours-read@55']:.3f} s | ffmpeg decode to rgb24: "
          f"{med['ffmpeg-rgb@55']:.3f} s | ratio {med['ours-read@55'] / med['ffmpeg-rgb@55']:.2f}")
    print(f"extract 60 s at minute 55: {med['ours@55']:.3f} s | ffmpeg decode+FFV1 write: "
          f"{med['ffmpeg-ffv1@55']:.3f} s | ratio {med['ours@55'] / med['ffmpeg-ffv1@55']:.2f}")


if __name__ == "__main__":
    main()
