"""The SLAM ceiling of a rendered evaluation sequence: what a perfect snow remover could give.

Per frame pair of a demo run's ``results/clips/eval/<sequence>.mkv``, the inlier matches (all,
and those on the scene, split by the renderer's snow layer as the metrics stage splits them) of:

* the input (``none``);
* oracles that paste the clean twin into the snow region: the renderer's ``alpha > 0.02``, and
  that region grown by ``harm.GROW_PX`` (the fringe the delivery codec smears around a flake);
* the clean twin as the snowy recording was delivered (the simulator's ``clean.mp4``: H.264 at the
  recording's ``crf`` and ``gop``, as ``video.mp4``; encoded here for a render from before it),
  the fair ceiling for a snow remover, which cannot undo the codec (the metrics stage's
  ``clean_delivered`` row);
* the clean twin as rendered (lossless: the metrics stage's ``clean`` row);
* each ``--model`` (through the enhancer's frame border, :func:`marinesnow.metrics.ood.model_enhancer`).

Each row is printed with its paired difference from the input and that difference's standard
error over the pairs. Detector and matcher are the metrics stage's defaults (SIFT, ratio 0.8,
MAGSAC++ at 1 px, the recording's intrinsics). Run it after ``make report``:

    .venv/bin/python bench/bench_slam_ceiling.py [--root .] [--sequence eval_heavy] [--model M ...]
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from marinesnow.clips import video
from marinesnow.metrics.features import FeatureOptions, keypoints_per_frame
from marinesnow.metrics.harm import GROW_PX, grow, read_snow_alpha


def _intrinsics(path: Path) -> np.ndarray:
    k = json.loads(path.read_text())
    return np.array([[k["fx"], 0, k["cx"]], [0, k["fy"], k["cy"]], [0, 0, 1.0]])


def _delivered(clean: np.ndarray, fps, spec: dict) -> np.ndarray:
    """The clean twin through the delivery codec of the snowy ``video.mp4``."""
    dl = spec.get("delivery", {})
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "clean.mp4"
        with video.VideoWriter(path, fps, codec="h264", crf=int(dl.get("crf", 23)), gop=dl.get("gop"),
                               threads=1) as w:
            for frame in clean:
                w.write(frame)
        return video.read_video(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, default=Path("."), help="a checkout after `make report`")
    ap.add_argument("--sequence", default="eval_heavy")
    ap.add_argument("--model", nargs="*", default=[], help="model files to score beside the ceiling")
    args = ap.parse_args(argv)
    root, seq = args.root, args.sequence
    clip = root / "results" / "clips" / "eval" / f"{seq}.mkv"
    meta = json.loads((root / "results" / "clips" / "eval" / f"{seq}.json").read_text())
    rec = Path(meta["source"]).parent if Path(meta["source"]).is_absolute() else root / Path(meta["source"]).parent
    snowy = video.read_video(clip)
    first = int(meta.get("first_frame_index", 0))
    clean = video.read_video(rec / "clean.mkv")[first:first + len(snowy)]
    alpha = read_snow_alpha(rec / "snow.npz", list(range(first, first + len(snowy))))
    regions = [alpha[first + i] for i in range(len(snowy))]
    grown = [grow(r) for r in regions]
    K, opts = _intrinsics(rec / "intrinsics.json"), FeatureOptions()
    spec = json.loads((rec / "meta.json").read_text()).get("spec", {})

    def inliers(frames):
        rows = keypoints_per_frame(list(frames), opts, K=K, regions=regions)[1:]
        return np.array([[r["matches_inlier"], r["inliers_scene"]] for r in rows], float)

    base = inliers(snowy)
    print(f"{seq}: {len(snowy)} frames; inlier matches per pair (all / on the scene), paired difference "
          "from the input ± its standard error")

    def line(name, got):
        d = got - base
        se = d.std(axis=0, ddof=1) / np.sqrt(len(d))
        print(f"  {name:34s} {got[:, 0].mean():7.2f} ({d[:, 0].mean():+6.2f} ± {se[0]:.2f})   "
              f"{got[:, 1].mean():7.2f} ({d[:, 1].mean():+6.2f} ± {se[1]:.2f})")

    line("none (the input)", base)
    line("oracle: clean in alpha > 0.02", inliers(np.where(r[..., None], c, x) for x, c, r in zip(snowy, clean, regions)))
    line(f"oracle: clean in it grown {GROW_PX} px", inliers(np.where(r[..., None], c, x)
                                                           for x, c, r in zip(snowy, clean, grown)))
    delivered = (video.read_video(rec / "clean.mp4")[first:] if (rec / "clean.mp4").is_file()
                 else _delivered(clean, meta["fps"], spec))
    line("clean twin, delivered (H.264)", inliers(delivered[:len(snowy)]))
    line("clean twin, lossless", inliers(clean))
    if args.model:
        import torch  # noqa: PLC0415

        from marinesnow.enhance.method import windows  # noqa: PLC0415
        from marinesnow.metrics.ood import model_enhancer  # noqa: PLC0415
        from marinesnow.models.checkpoint import load_model  # noqa: PLC0415

        torch.set_num_threads(2)
        for m in args.model:
            enh = model_enhancer(load_model(m).eval())
            line(Path(m).name, inliers(enh(w) for _, w in windows(iter(snowy), 5, indices=True)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
