"""Shared fixtures: small generated recordings (real encoders, real files)."""

from __future__ import annotations

import os
from fractions import Fraction
from pathlib import Path

import av
import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
# ../shared/data/subvo beside the checkout (CI lays shared/ there); MARINESNOW_SUBVO overrides.
SUBVO = Path(os.environ.get("MARINESNOW_SUBVO", REPO.parent / "shared" / "data" / "subvo"))

# Where SLURM's client is installed and no controller answers (CI installs it for
# tests/workflow/test_slurm.py, which starts and stops its own), every Snakemake start waits
# about 10 s: snakemake-executor-plugin-slurm runs `scontrol show config` while it loads (for a
# help text), and scontrol retries until the plugin's timeout. The suite starts Snakemake hundreds
# of times. An empty SLURM configuration makes scontrol fail at once; the SLURM test restores the
# machine's own (NO_SLURM_CONF). A SLURM_CONF the caller set is kept.
NO_SLURM_CONF = os.devnull
os.environ.setdefault("SLURM_CONF", NO_SLURM_CONF)


def pattern_frame(i: int, h: int = 48, w: int = 64) -> np.ndarray:
    """A frame whose content identifies its index (a moving bar plus a per-frame level)."""
    img = np.zeros((h, w, 3), np.uint8)
    yy, xx = np.mgrid[0:h, 0:w]
    img[..., 0] = (i * 7) % 256
    img[..., 1] = ((xx * 4 + i * 3) % 256).astype(np.uint8)
    img[..., 2] = ((yy * 5) % 256).astype(np.uint8)
    img[: h // 4, : (i % w)] = 255
    return img


def make_h264(path: Path, n: int, fps: int = 10, gop_s: float = 6.0, h: int = 48, w: int = 64,
              bframes: int = 2) -> Path:
    """An H.264 MP4 with a fixed keyframe interval of ``gop_s`` seconds and B-frames."""
    gop = int(round(gop_s * fps))
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=fps, options={
            "g": str(gop), "keyint_min": str(gop), "sc_threshold": "0", "crf": "18",
            "bf": str(bframes), "preset": "ultrafast" if bframes == 0 else "veryfast"})
        s.width, s.height, s.pix_fmt = w, h, "yuv420p"
        s.codec_context.time_base = Fraction(1, fps)
        for i in range(n):
            f = av.VideoFrame.from_ndarray(pattern_frame(i, h, w), format="rgb24")
            f.pts = i
            f.time_base = s.codec_context.time_base
            for p in s.encode(f):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    return path


def make_stand_in(path: Path, seconds: int, w: int = 2048, h: int = 1080, fps: int = 25) -> Path:
    """A two-frame H.264 video whose header says ``seconds`` long at ``w``x``h``: a stand-in
    recording for dry runs, which probe durations and sizes but decode nothing."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=fps, options={"preset": "ultrafast"})
        s.width, s.height, s.pix_fmt = w, h, "yuv420p"
        s.codec_context.time_base = Fraction(1, fps)
        for pts in (0, seconds * fps):
            f = av.VideoFrame.from_ndarray(np.zeros((h, w, 3), np.uint8), format="rgb24")
            f.pts, f.time_base = pts, s.codec_context.time_base
            for p in s.encode(f):
                c.mux(p)
        for p in s.encode():
            c.mux(p)
    return path


@pytest.fixture(scope="session")
def h264_recording(tmp_path_factory) -> Path:
    """40 s at 10 fps, a keyframe every 6 s (so most clip starts fall between keyframes)."""
    return make_h264(tmp_path_factory.mktemp("rec") / "rec.mp4", 400)


@pytest.fixture
def subvo() -> Path:
    if not (SUBVO / "images").is_dir():
        pytest.skip("../shared/data/subvo is absent")
    return SUBVO


@pytest.fixture
def one_torch_thread():
    """One intra-op torch thread: on a shared 2-core machine, OpenMP threads wait on each other."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="session")
def chromium() -> str:
    """Debian's chromium for the report-page tests: skipped where it is not installed, except
    in CI (.ci/run installs it), where its absence is a failure."""
    from marinesnow.report.browser import find_chromium

    path = find_chromium()
    if path is None:
        if os.environ.get("CI"):
            pytest.fail("chromium is not installed (.ci/run installs it with apt-get)")
        pytest.skip("chromium is not installed (apt-get install chromium)")
    return path


@pytest.fixture
def clip(tmp_path) -> Path:
    """Seven random 42x30 frames at 12.5 fps, as a lossless FFV1 file (the enhancement tests)."""
    from marinesnow.clips import video

    frames = np.random.default_rng(7).integers(0, 256, (7, 30, 42, 3), dtype=np.uint8)
    path = tmp_path / "in.mkv"
    video.write_video(path, frames, Fraction(25, 2))
    return path
