"""Report section, first on the page: does the enhancement help SLAM?

The analogue of the paper's Table I (average dense-map points per method) beside the other
SLAM-relevance figures, averaged over the evaluation sequences, one line per method saying
what it does to mapping and tracking compared with no enhancement, and a chart of the same
ratios. The clean twin is the ceiling, twice: as rendered (method ``clean``: no snow, no codec)
and as the input was delivered (``clean_delivered``: through the same H.264, what a snow remover
can reach, since it cannot undo the codec); ``recovered`` is each method's share of the snow's
damage recovered, ``(method − none) / (clean − none)``, ``recovered (delivered)`` the same against
``clean_delivered``. A method that changes the
scene off the snow (:data:`HARM_PSNR_DB`, :data:`HARM_COLOUR_LEVELS`) is flagged. Built from
``results/metrics/summary.json`` only.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from .layout import esc, figure_uri, fmt, img, pyplot, section, table

#: (key, header, format, which way is better: +1 more, -1 less, 0 neither).
COLUMNS = [
    ("dense_points", "dense points (Table I)", "{:,.0f}", +1),
    ("keypoints_per_frame", "keypoints / frame", "{:.0f}", 0),
    ("matches_inlier_per_pair", "inlier matches / pair", "{:.0f}", +1),
    ("sfm_registered_fraction", "SfM registered", "{:.0%}", +1),
    ("psnr", "PSNR (dB)", "{:.2f}", +1),
    ("ssim", "SSIM", "{:.4f}", +1),
    ("ate_rmse", "ATE RMSE", "{:.3g}", -1),
    ("dense_points_recovered", "dense recovered", "{:.0%}", +1),
    ("matches_inlier_per_pair_recovered", "inliers recovered", "{:.0%}", +1),
    ("matches_inlier_per_pair_recovered_delivered", "inliers recovered (delivered)", "{:.0%}", +1),
    ("matches_inlier_scene_per_pair", "scene inliers / pair", "{:.0f}", +1),
    ("keypoints_scene_per_frame", "scene keypoints / frame", "{:.0f}", 0),
    ("keypoints_snow_per_frame", "snow keypoints / frame", "{:.0f}", -1),
    # neither way: 100 % is the clean twin, above it darker than the truth
    ("snow_removed", "snow light removed", "{:.0%}", 0),
    ("psnr_off_snow_vs_input", "off-snow PSNR vs input (dB)", "{:.1f}", 0),
    ("colour_shift_off_snow", "colour shift off snow", "{:.2f}", -1),
    ("changed_off_snow", "off-snow pixels changed > 10 levels", "{:.3%}", -1),
    # neither way: smoothing (a median, a codec) lowers it too; only above the input's it flags jitter
    ("warp_error", "warp error (grey levels)", "{:.2f}", 0),
]
#: A method changes the scene when, off the snow, its output is further from its input than the
#: clean twin is (where there is one; else than this PSNR in dB), or shifts the mean colour by
#: more than this (grey levels).
HARM_PSNR_DB = 40.0
HARM_COLOUR_LEVELS = 2.0
#: ... or changes more of its pixels off the snow by over ``harm.CHANGE_LEVELS`` than this share (and
#: than the clean twin does): confident blobs on the scene, which neither figure above sees
HARM_CHANGED_SHARE = 1e-3
#: A method is less stable than its input when its warping error on the static scene
#: (:mod:`marinesnow.metrics.stability`) exceeds no enhancement's by more than this factor.
STABILITY_TOLERANCE = 1.02
CEILING = "clean"
#: The rows that are not methods: the clean twin as rendered and as delivered.
CEILINGS = (CEILING, "clean_delivered")
#: The ratios to no enhancement that the verdict and the chart use.
RATIOS = [("dense_points", "dense points", "mapping"),
          ("matches_inlier_per_pair", "inlier matches", "tracking"),
          ("keypoints_per_frame", "keypoints", "snow detections")]


def _mean(values) -> float | None:
    v = [float(x) for x in values if x is not None and np.isfinite(float(x))]
    return float(np.mean(v)) if v else None


def method_table(rows: list[dict]) -> dict[str, dict]:
    """Per method: the mean of every column over the sequences it was measured on, ``n``
    (that count) and ``ratio_<key>``: its mean over the mean of ``none`` on the same sequences."""
    methods = list(dict.fromkeys(r["method"] for r in rows))
    by = {(r["method"], r["sequence"]): r for r in rows}
    out = {}
    for m in methods:
        mine = [r for r in rows if r["method"] == m]
        entry = {"n": len(mine), **{k: _mean(r.get(k) for r in mine) for k, *_ in COLUMNS}}
        for key, *_ in RATIOS:
            pairs = [(r.get(key), by.get(("none", r["sequence"]), {}).get(key)) for r in mine]
            pairs = [(a, b) for a, b in pairs if a is not None and b is not None]
            base = sum(b for _, b in pairs)
            entry[f"ratio_{key}"] = sum(a for a, _ in pairs) / base if pairs and base > 0 else None
        out[m] = entry
    return out


def _pct(r: float | None) -> str:
    return "–" if r is None else f"{(r - 1) * 100:+.1f}%"


def verdicts(table_: dict[str, dict], kinds: dict[str, str]) -> list[tuple[str, bool]]:
    """Sentences (text, good) saying what each method does to SLAM, learned models first."""
    others = [m for m in table_ if m not in ("none", *CEILINGS)]
    if "none" not in table_ or not others:
        return []
    out = harm_flags(table_, others)
    for key, label, role in RATIOS[:2]:
        scored = [(table_[m][f"ratio_{key}"], m) for m in others if table_[m][f"ratio_{key}"] is not None]
        if not scored:
            continue
        r, m = max(scored)
        if r > 1:
            out.append((f"Best for {role}: {m}, {_pct(r)} {label} over no enhancement.", True))
        else:
            out.append((f"For {role}, no method beats no enhancement (the best, {m}, has {_pct(r)} {label}).", False))
    for m in sorted(others, key=lambda m: (kinds.get(m) != "model", others.index(m))):
        t = table_[m]
        parts = [f"{_pct(t[f'ratio_{k}'])} {label}" for k, label, _ in RATIOS if t[f"ratio_{k}"] is not None]
        if parts:
            good = (t["ratio_dense_points"] or 0) >= 1 and (t["ratio_matches_inlier_per_pair"] or 0) >= 1
            who = f"{m} (ours)" if kinds.get(m) == "model" else m
            sr = t.get("snow_removed")  # what SLAM's figures hang on: how much of the snow went
            took = f"; it takes away {sr:.0%} of the snow's light (the clean twin: 100%)" if sr is not None else ""
            out.append((f"{who}: {', '.join(parts)} against no enhancement{took}.", good))
    return out


def harm_flags(table_: dict[str, dict], methods: list[str]) -> list[tuple[str, bool]]:
    """A (text, False) line for each method that changes the scene off the snow."""
    out = []
    bar = (table_.get(CEILING) or {}).get("psnr_off_snow_vs_input") or HARM_PSNR_DB
    share_bar = max(HARM_CHANGED_SHARE, (table_.get(CEILING) or {}).get("changed_off_snow") or 0.0)
    for m in methods:
        ps, cs = table_[m].get("psnr_off_snow_vs_input"), table_[m].get("colour_shift_off_snow")
        ch = table_[m].get("changed_off_snow")
        if (ps is not None and ps < bar) or (cs is not None and cs > HARM_COLOUR_LEVELS) or \
                (ch is not None and ch > share_bar):
            out.append((f"{m} changes the scene off the snow: {fmt(ps, '{:.1f}')} dB from its input (the bar: "
                        f"{bar:.1f} dB), mean colour shifted by {fmt(cs, '{:.2f}')} grey levels (the bar: "
                        f"{HARM_COLOUR_LEVELS:.0f}), {fmt(ch, '{:.3%}')} of its pixels changed by more than 10 "
                        f"levels (the bar: {share_bar:.3%}).", False))
        we, base = table_[m].get("warp_error"), (table_.get("none") or {}).get("warp_error")
        if we is not None and base is not None and we > base * STABILITY_TOLERANCE:
            out.append((f"{m} is less stable than its input: frame-to-frame warping error {we:.2f} grey levels "
                        f"on the static scene against {base:.2f} without enhancement.", False))
    return out


def _chart(table_: dict[str, dict]) -> str:
    plt = pyplot()
    methods = [m for m in table_ if m not in ("none", *CEILINGS)]
    fig, ax = plt.subplots(figsize=(max(5.0, 1.6 * len(methods) + 2), 3.0), dpi=100)
    width = 0.8 / len(RATIOS)
    for j, (key, label, role) in enumerate(RATIOS):
        vals = [table_[m][f"ratio_{key}"] for m in methods]
        ax.bar(np.arange(len(methods)) + (j - (len(RATIOS) - 1) / 2) * width,
               [np.nan if v is None else v for v in vals], width, label=f"{label} ({role})")
    ax.axhline(1.0, color="#333", lw=1, ls="--")
    ax.set_xticks(np.arange(len(methods)), methods, fontsize=9)
    ax.set_ylabel("× no enhancement", fontsize=9)
    ax.tick_params(labelsize=8)
    ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return img(figure_uri(fig, None), "ratios to no enhancement",
               "mean over the sequences, relative to no enhancement (dashed line)")


def render(files: list[str], ctx) -> str:
    summary = next((Path(f) for f in files if Path(f).name == "summary.json"), None)
    rows = json.loads(summary.read_text()).get("rows", []) if summary and summary.exists() else []
    if not rows:
        return section("Does it help SLAM?", '<p class="note">No metrics yet.</p>', "summary")
    methods_cfg = ((ctx.config.get("enhance") or {}).get("methods") or {})
    kinds = {m: (spec or {}).get("kind", m) for m, spec in methods_cfg.items()}
    tab = method_table(rows)
    n_seq = len({r["sequence"] for r in rows})
    body = [f'<p class="note">Averages over {n_seq} evaluation sequence{"s" if n_seq != 1 else ""}. '
            "What SLAM needs: more points in the dense reconstruction (mapping; the paper's Table I), "
            "more frame-to-frame inlier matches (tracking); fewer keypoints means fewer detections on "
            "snow, but only together with more inliers. PSNR, SSIM and ATE need ground truth (rendered "
            "footage has it). Details per sequence below.</p>"]
    if "clean_delivered" in tab:
        body.append('<p class="note">Two ceilings: the clean twin as rendered (lossless), and as the input '
                    "was delivered (the same H.264). The gap between them is the codec's, not the snow's: a "
                    "snow remover works on the delivered input and cannot win it back, so "
                    "<em>inliers recovered (delivered)</em> is its share of what it could recover.</p>")
    said = verdicts(tab, kinds)
    headline = [(t, g) for t, g in said if t.startswith(("Best for", "For ")) or " changes the scene " in t]
    body += [f'<p class="verdict{"" if good else " bad"}">{esc(text)}</p>' for text, good in headline]
    per_method = [t for t, _ in said if (t, _) not in headline]
    if per_method:
        body.append('<ul class="note">' + "".join(f"<li>{esc(t)}</li>" for t in per_method) + "</ul>")
    names = list(tab)
    best = set()
    for c, (key, _, f, way) in enumerate(COLUMNS, start=1):
        shown = {i: fmt(tab[m][key], f) for i, m in enumerate(names)
                 if tab[m][key] is not None and m not in CEILINGS}  # the best method, not a ceiling
        if not way or len(set(shown.values())) < 2:
            continue  # nothing to choose between
        pick = (max if way > 0 else min)(shown, key=lambda i: tab[names[i]][key])
        best |= {(i, c) for i, v in shown.items() if v == shown[pick]}
    units = {r.get("ate_unit") for r in rows if r.get("ate_rmse") is not None}
    ate = f"ATE RMSE ({units.pop()})" if len(units) == 1 and None not in units else "ATE RMSE"
    header = ["method"] + [ate if k == "ate_rmse" else h for k, h, _, _ in COLUMNS] + ["dense vs none"]
    label = {CEILING: "clean twin (ceiling)", "clean_delivered": "clean twin as delivered (H.264 ceiling)"}
    body.append(table(header, [[f"{m} (ours)" if kinds.get(m) == "model" else label.get(m, m)]
                               + [fmt(tab[m][k], f) for k, _, f, _ in COLUMNS]
                               + [fmt(tab[m]["ratio_dense_points"], "{:.3f}×")] for m in names],
                      left=1, best=best))
    if len(names) > 1 and "none" in tab:
        body.append(_chart(tab))
    return section("Does it help SLAM?", "".join(body), "summary")
