"""The summary table: one row per evaluation sequence × enhancement method (CSV and JSON).

Rows come from the ``metrics.json`` of each pair. Beside the raw figures, ``*_vs_none``
columns give the ratio to the same sequence without enhancement (method ``none``), the
paper's way of reading its Table I (dense points: none 893,076 → ours 1,142,521.5 = 1.28).
Where the sequence has a clean twin (method ``clean``, the ceiling), ``*_recovered`` columns
give each method's share of the snow's damage recovered, ``(method − none) / (clean − none)``
(1: as good as no snow at all; 0: no better than the input; negative: worse than the input).
Where it also has the clean twin as the input was delivered (method ``clean_delivered``: through
the same codec, the ceiling a snow remover can reach), ``*_recovered_delivered`` columns give the
same share against that ceiling.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import UserError
from ..outputs import atomic_output, write_json
from .evaluate import SUMMARY_KEYS

#: Columns compared with method ``none`` of the same sequence.
RATIO_KEYS = ["dense_points", "keypoints_per_frame", "matches_inlier_per_pair", "sfm_points"]
#: Columns whose share of the snow's damage recovered is given (against ``none`` and ``clean``).
RECOVERED_KEYS = ["dense_points", "matches_inlier_per_pair", "matches_inlier_scene_per_pair",
                  "keypoints_scene_per_frame", "psnr", "ssim"]
#: The ceilings, measured like methods: the clean twin as rendered, and as the input was delivered.
CEILINGS = {"clean": "recovered", "clean_delivered": "recovered_delivered"}


def load_rows(files: list[str | os.PathLike]) -> list[dict]:
    """One flat dict per ``metrics.json``: sequence, method, the figures, timings, paths."""
    rows = []
    for f in files:
        f = Path(f)
        try:
            d = json.loads(f.read_text())
        except (OSError, ValueError) as err:
            raise UserError(f, f"is not a readable metrics.json ({err})") from None
        m = d.get("metrics", {})
        row = {"sequence": d.get("sequence", f.parent.name), "method": d.get("method", f.parent.parent.name)}
        row.update({k: m.get(k) for k in SUMMARY_KEYS})
        row.update({f"time_{k}_s": v for k, v in d.get("timings_s", {}).items() if k != "total"})
        row["detector"] = d.get("detector")
        row["dir"] = str(f.parent)
        rows.append(row)
    return rows


def summary_table(files: list[str | os.PathLike]) -> pd.DataFrame:
    """The table (sorted by sequence, then ``none`` first, then method name)."""
    df = pd.DataFrame(load_rows(files))
    if df.empty:
        return pd.DataFrame(columns=["sequence", "method", *SUMMARY_KEYS])
    for key in RATIO_KEYS:
        base = df[df["method"] == "none"].set_index("sequence")[key].astype(float)
        df[f"{key}_vs_none"] = [
            (float(v) / base[s]) if s in base.index and v is not None and base[s] and np.isfinite(base[s]) else None
            for s, v in zip(df["sequence"], df[key])
        ]
    for key in RECOVERED_KEYS:
        if key not in df:
            continue
        base = df[df["method"] == "none"].set_index("sequence")[key].astype(float)
        for ceiling, suffix in CEILINGS.items():
            if ceiling != "clean" and ceiling not in set(df["method"]):
                continue  # (the 'clean' columns always: empty without a clean twin)
            top = df[df["method"] == ceiling].set_index("sequence")[key].astype(float)
            df[f"{key}_{suffix}"] = [_share(v, base.get(s), top.get(s)) for s, v in zip(df["sequence"], df[key])]
    # none first, the ceilings (clean, clean_delivered) last
    order = df["method"].map(lambda m: (m != "none", m in CEILINGS, m))
    df = df.assign(_o=order).sort_values(["sequence", "_o"]).drop(columns="_o").reset_index(drop=True)
    return df


def _share(value, none, clean) -> float | None:
    """``(value − none) / (clean − none)``, or None where undefined."""
    try:
        v, a, b = float(value), float(none), float(clean)
    except (TypeError, ValueError):
        return None
    if not all(np.isfinite([v, a, b])) or abs(b - a) < 1e-9:
        return None
    return (v - a) / (b - a)


def write_summary(files: list[str | os.PathLike], csv_path: str | os.PathLike, json_path: str | os.PathLike) -> pd.DataFrame:
    """Write the table as CSV and JSON (``{"columns": [...], "rows": [{...}]}``), atomically."""
    df = summary_table(files)
    with atomic_output(csv_path) as tmp:
        df.to_csv(tmp, index=False)
    records = json.loads(df.to_json(orient="records"))
    write_json(json_path, {"columns": list(df.columns), "rows": records,
                           "ratio_keys": RATIO_KEYS, "recovered_keys": RECOVERED_KEYS, "n_rows": len(records)})
    return df
