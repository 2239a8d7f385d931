"""The ceiling of the out-of-domain check: how much PSNR a perfect snow remover could gain.

For each validation item of a pre-training recipe (``config/pretrain.yaml``: held-out SUBVO
frames and a held-out render in other waters, with composited snow), the gain of an oracle that
restores exactly the pixels whose composed snow layer exceeds 10, 20, 30 and 60 grey levels, and
the share of the input's squared error in pixels at most 10 levels off (the masks' faint haze
and sensor noise). With ``--model`` also that model's gain, beside the ceiling.

Needs the demo's frame and mask stores (``make``) and ``../shared/data/subvo``.

    .venv/bin/python bench/bench_ood_ceiling.py [--config config/pretrain.yaml] [--model results/pretrain/model.pt]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import yaml

from marinesnow.metrics.ood import model_enhancer, oracle_gains, score_items
from marinesnow.train.pretrain import pretrain_data


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="config/pretrain.yaml")
    ap.add_argument("--root", default=".")
    ap.add_argument("--model", help="a model file to score beside the ceiling")
    args = ap.parse_args(argv)
    doc = yaml.safe_load(Path(args.config).read_text())
    _, items, _ = pretrain_data(doc, Path(args.root), frames=5)
    rows = oracle_gains(items)
    if args.model:
        from marinesnow.models.checkpoint import load_model  # noqa: PLC0415

        for r, s in zip(rows, score_items(model_enhancer(load_model(args.model)), items)):
            r["model_gain"] = s["output_psnr"] - s["input_psnr"]
    keys = [k for k in rows[0] if k not in ("source", "index")]
    print(f"{'item':18s} " + " ".join(f"{k:>22s}" for k in keys))
    for r in rows:
        print(f"{r['source'] + ' ' + str(r['index']):18s} " + " ".join(f"{r[k]:22.2f}" for k in keys))
    for name, fn in (("mean", np.mean), ("min", np.min)):
        print(f"{name:18s} " + " ".join(f"{fn([r[k] for r in rows]):22.2f}" for k in keys))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
