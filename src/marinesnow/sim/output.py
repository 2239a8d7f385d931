"""Writing a rendered recording and its ground truth: :func:`simulate_recording`.

Files written into the recording's folder (all at once: a temporary sibling folder is renamed
into place at the end, so a failed run leaves nothing half-written):

``video.mkv``        the snowy recording (FFV1, lossless RGB)
``video.mp4``        the same recording as ROV footage is delivered: H.264 (yuv420p, ``delivery.crf``,
                     a keyframe every ``delivery.gop`` frames) in MP4, so the clip stage meets a
                     real codec; the clean twin and the ground truth stay lossless
``clean.mkv``        its clean twin (same camera, scene, light and sensor noise; no particles)
``clean.mp4``        the clean twin delivered as ``video.mp4`` is (same codec and settings): the fair
                     ceiling of a snow remover, which cannot undo what the codec did to the input
``poses.txt``        camera-to-world poses, TUM format ``t tx ty tz qx qy qz qw`` (world z up, m)
``intrinsics.json``  pinhole ``fx fy cx cy width height`` (OpenCV convention, no distortion)
``depth.npz``        ``frames`` (n,) int32 and ``depth`` (n, H, W) float32 z-depth in metres
                     (0 where a ray meets nothing within ``max_range_m``) every ``depth_every``
                     frames
``snow.npz``         per-frame ground truth of the snow layer: ``visible`` (N,) int32 particles
                     that brighten the frame by at least ``snow.visible_threshold``; ``drawn``
                     (N,) int32 particles drawn at all; ``alpha`` (N, H, W) uint8 snow occlusion
                     (x 255); ``particles`` (M, 7) float32 rows ``frame u v z radius_px
                     diameter_mm contrast`` of the visible ones
``meta.json``        the resolved spec, seeds, package version, counts

Everything is a function of the spec: a rerun writes byte-identical files.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import time
import zipfile
from pathlib import Path

import numpy as np

from .. import __version__
from ..clips.video import VideoWriter
from ..outputs import discard, release, temporary_path, write_json
from .camera import tum_lines
from .presets import resolve_spec
from .render import Recording

log = logging.getLogger("marinesnow.sim")

FILES = ("video.mkv", "video.mp4", "clean.mkv", "clean.mp4", "poses.txt", "intrinsics.json", "depth.npz", "snow.npz", "meta.json")


class NpzStream:
    """An ``.npz`` (zip of ``.npy``) written incrementally: large arrays frame by frame.

    Entries get the zip's fixed 1980 timestamp, so equal content gives equal bytes.
    """

    def __init__(self, path: Path):
        # Level 1: a quarter of level 6's time on the per-frame snow alpha, 30 % larger files.
        self.zf = zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1)

    def add(self, name: str, array: np.ndarray) -> None:
        with self.zf.open(name + ".npy", "w", force_zip64=True) as fh:
            np.lib.format.write_array(fh, np.ascontiguousarray(array), allow_pickle=False)

    @contextlib.contextmanager
    def stream(self, name: str, shape: tuple, dtype):
        """Yield a function that appends one slice ``array[i]`` (shape ``shape[1:]``) at a time;
        exactly ``shape[0]`` must be appended."""
        dtype = np.dtype(dtype)
        count = [0]
        with self.zf.open(name + ".npy", "w", force_zip64=True) as fh:
            header = {"descr": np.lib.format.dtype_to_descr(dtype), "fortran_order": False, "shape": tuple(shape)}
            np.lib.format.write_array_header_1_0(fh, header)

            def append(a):
                a = np.ascontiguousarray(a, dtype)
                if a.shape != tuple(shape[1:]):
                    raise ValueError(f"{name}: slice of shape {a.shape}, expected {shape[1:]}")
                fh.write(a.tobytes())
                count[0] += 1

            yield append
        if count[0] != shape[0]:
            raise ValueError(f"{name}: {count[0]} slices written, {shape[0]} declared")

    def close(self) -> None:
        self.zf.close()


def _replace_dir(tmp: Path, out_dir: Path) -> None:
    if out_dir.exists():
        old = out_dir.with_name(f".{out_dir.name}.old{os.getpid()}")
        os.replace(out_dir, old)
        os.replace(tmp, out_dir)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, out_dir)


def simulate_recording(spec: dict, out_dir: str | os.PathLike, name: str | None = None,
                       progress: bool = False) -> dict:
    """Render one recording (one entry of ``simulate.recordings``) into ``out_dir``.

    Returns the content of ``meta.json``. Raises :class:`UserError` for a bad spec.
    """
    out_dir = Path(out_dir)
    name = name or out_dir.name
    full = resolve_spec(spec, f"simulate.recordings.{name}")
    t_start = time.perf_counter()
    cpu_start = time.process_time()
    rec = Recording(full)
    H, W, N = rec.intr.height, rec.intr.width, rec.n_frames
    every = int(full["depth_every"])
    depth_frames = list(range(0, N, every)) if every > 0 else []
    log.info("%s: %d frames %dx%d @ %g fps, %s path, scene tile %dx%d cells (%.1f s setup)", name, N, W, H,
             rec.fps, full["path"], rec.tile.height.shape[1], rec.tile.height.shape[0],
             time.perf_counter() - t_start)

    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = temporary_path(out_dir)  # a folder: swept and removed on signals like any temporary file
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    bar = None
    try:
        snowy_w = VideoWriter(tmp / "video.mkv", rec.fps)
        clean_w = VideoWriter(tmp / "clean.mkv", rec.fps)
        dl = full["delivery"]
        # x264 with threads chose differently between runs: one thread, same bytes
        mp4_w, clean_mp4_w = (VideoWriter(tmp / f, rec.fps, codec="h264", crf=int(dl["crf"]), gop=int(dl["gop"]),
                                          threads=1) for f in ("video.mp4", "clean.mp4"))
        depth_z = NpzStream(tmp / "depth.npz")
        snow_z = NpzStream(tmp / "snow.npz")
        visible = np.zeros(N, np.int32)
        drawn = np.zeros(N, np.int32)
        tables = []
        poses = []
        if progress:
            from tqdm import tqdm
            bar = tqdm(total=N, unit="frame", desc=name, mininterval=1.0)
        t0 = time.perf_counter()
        with snowy_w, clean_w, mp4_w, clean_mp4_w, \
                depth_z.stream("depth", (len(depth_frames), H, W), np.float32) as put_depth, \
                snow_z.stream("alpha", (N, H, W), np.uint8) as put_alpha:
            for fr in rec.frames():
                snowy_w.write(fr.snowy)
                mp4_w.write(fr.snowy)
                clean_w.write(fr.clean)
                clean_mp4_w.write(fr.clean)
                if fr.index in depth_frames:
                    put_depth(fr.depth)
                put_alpha(np.clip(fr.alpha * 255 + 0.5, 0, 255).astype(np.uint8))
                visible[fr.index] = len(fr.particles)
                drawn[fr.index] = fr.in_view
                if len(fr.particles):
                    tables.append(np.concatenate([np.full((len(fr.particles), 1), fr.index, np.float32),
                                                  fr.particles], 1))
                poses.append(fr.pose)
                if bar is not None:
                    bar.update()
                elif (fr.index + 1) % max(1, N // 5) == 0:
                    log.info("%s: %d/%d frames (%.1f fps)", name, fr.index + 1, N,
                             (fr.index + 1) / (time.perf_counter() - t0))
        depth_z.add("frames", np.asarray(depth_frames, np.int32))
        depth_z.close()
        snow_z.add("visible", visible)
        snow_z.add("drawn", drawn)
        snow_z.add("particles", np.concatenate(tables) if tables else np.zeros((0, 7), np.float32))
        snow_z.close()
        (tmp / "poses.txt").write_text(tum_lines(rec.times, poses))
        write_json(tmp / "intrinsics.json", rec.intr.to_json())
        meta = {
            "name": name,
            "package": "marinesnow",
            "version": __version__,
            "spec": full,
            "seeds": {"scene": full["scene"]["seed"], "path": full["path_seed"], "snow": full["snow"]["seed"],
                      "sensor": full["sensor"]["seed"]},
            "frame_count": N,
            "fps": rec.fps,
            "width": W,
            "height": H,
            "duration_s": N / rec.fps,
            "depth_frames": len(depth_frames),
            # the vehicle as rendered: the configured one, or randomise's seeded draw
            "vehicle": {"altitude_m": rec.path.altitude, "lamps": rec.water.layout.to_json()},
            "visible_particles_mean": float(visible.mean()) if N else 0.0,
            "visible_particles_max": int(visible.max()) if N else 0,
            "files": list(FILES),
        }
        write_json(tmp / "meta.json", meta)
        _replace_dir(tmp, out_dir)
        release(tmp)
    except BaseException:
        discard(tmp)
        raise
    finally:
        if bar is not None:
            bar.close()
    dt = time.perf_counter() - t_start
    cpu = time.process_time() - cpu_start
    log.info("%s: wrote %s in %.1f s, %.1f s CPU (%.1f frames/s; %.1f visible particles per frame)", name, out_dir,
             dt, cpu, N / dt, meta["visible_particles_mean"])
    return meta
