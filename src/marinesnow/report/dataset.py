"""Report section: the pseudo-ground-truth dataset (summary table, masks, Fig. 2-style examples).

``files``: what ``workflow/rules/dataset.smk`` registers: the dataset ``summary.json``, the
manifest and sequence tables, the clean frame stores, and per snow clip ``masks.npy`` and
``info.json``. Examples are composed here from the stores exactly as training composes them.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from ..dataset.compose import add_snow
from .layout import esc, img, png_data_uri, section, table


def _pick(files: list[str], suffix: str) -> list[Path]:
    return [Path(f) for f in files if f.endswith(suffix)]


def example_rows(summary: dict, pairs, n: int, root: Path) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    """Up to ``n`` examples ``(caption, mask, clean, snowy)``, one per sequence, test split first.

    Deterministic: evenly spaced sequences, each at its middle frame. ``mask`` is the positive
    part of ``M_t`` (snow on black, as in the paper's Fig. 2).
    """
    stores = summary.get("stores") or {}
    cols = {k: pairs.column(k).to_pylist() for k in pairs.column_names}
    seqs = {}
    for r in range(len(cols["sequence"])):
        seqs.setdefault((cols["split"][r] != "test", cols["sequence"][r]), []).append(r)
    keys = sorted(seqs)
    if not keys:
        return []
    picks = [keys[round(i * (len(keys) - 1) / max(1, n - 1))] for i in range(min(n, len(keys)))]
    out = []
    for key in dict.fromkeys(picks):
        rows = seqs[key]
        r = rows[len(rows) // 2]
        clip, t_clean, mid, t_mask = (cols["clean_clip"][r], cols["clean_frame"][r], cols["mask"][r],
                                      cols["mask_frame"][r])
        dx, dy = cols["dx"][r], cols["dy"][r]
        snow_clip, k = mid.rsplit("/p", 1)
        clean = np.load(root / stores["clean"][clip], mmap_mode="r")
        masks = np.load(root / stores["masks"][snow_clip], mmap_mode="r")
        m = np.asarray(masks[int(k), t_mask])
        h, w = m.shape[:2]
        c = np.ascontiguousarray(clean[t_clean, dy:dy + h, dx:dx + w])
        caption = (f"{cols['split'][r]} sequence {cols['sequence'][r]}, frame {cols['frame'][r]}: "
                   f"{clip} frame {t_clean} at ({dx}, {dy}) + {mid} frame {t_mask}")
        out.append((caption, np.clip(m, 0, 255).astype(np.uint8), c, add_snow(c, m)))
    return out


def render(files: list[str], ctx) -> str:
    summaries = _pick(files, "summary.json")
    if not summaries:
        return section("Paired dataset", '<p class="note">No dataset summary was produced.</p>', "dataset")
    summary_path = summaries[0]
    summary = json.loads(summary_path.read_text())
    root = Path.cwd()
    opts = (ctx.config.get("dataset") or {}) if getattr(ctx, "config", None) else {}
    n_examples = int(opts.get("report_examples", 3))
    width = int(ctx.options.get("thumbnail_width", 240)) if getattr(ctx, "options", None) else 240

    body = []
    disjoint = summary.get("disjoint", {})
    body.append(
        f'<p class="note">Pairs (I_snow, I_GT) composed from real snow: M_t = I_t − I_med of static patches '
        f"of the snow clips, added at a random offset (fixed per sequence) and a sliding temporal window onto "
        f"minimal-snow clean clips: I_snow = clip(I_GT(x+Δx, y+Δy) + M_t, 0, 255). "
        f"{summary['sequences']} sequences, {summary['pairs']:,} pairs; mask sequences shorter than a "
        f"sequence continue by <code>{esc(summary.get('mask_continuation'))}</code>. Test split disjoint from "
        f"training: clean clips {'yes' if disjoint.get('clean') else 'no'}, masks "
        f"{'yes' if disjoint.get('masks') else 'no'}.</p>")
    rows = []
    for split, s in summary["splits"].items():
        rows.append((split, s["sequences"], f"{s['pairs']:,}", s["sequence_length"], ", ".join(s["sizes"]) or "–",
                     ", ".join(s["clean_clips"]) or "–", len(s["masks"])))
    body.append(table(["split", "sequences", "pairs", "frames / sequence", "pair size", "clean clips", "masks"],
                      rows, left=1))
    man = summary.get("manifest", {})
    body.append(f'<p class="note">seed {esc(summary.get("seed"))} · config hash '
                f'<code>{esc(summary.get("config_hash", "")[:16])}</code> · manifest '
                f'<code>{esc(Path(man.get("path", "manifest.parquet")).name)}</code> {man.get("rows", 0):,} rows, '
                f'sha256 <code>{esc(man.get("sha256", "")[:16])}</code></p>')

    stats = summary.get("mask_stats") or {}
    if stats:
        mrows = []
        for mid, s in stats.items():
            leak = s.get("leakage_rms_mean")
            mrows.append((mid, "[" + ", ".join(map(str, s["box"])) + "]", s["frames"], s["mode"],
                          f"{100 * s['snow_fraction_mean']:.2f}%", f"{s['particles_mean']:.1f}",
                          "–" if leak is None else f"{leak:.2f}"))
        body.append("<h3>Snow masks</h3>")
        body.append(table(["mask", "box [x, y, w, h]", "frames", "mode", "snow pixels", "particles / frame",
                           "leakage RMS (grey)"], mrows, left=2))
    infos = _pick(files, "info.json")
    if infos:
        prow = []
        for p in infos:
            info = json.loads(p.read_text())
            cands = info.get("candidates", [])
            prow.append((info["clip"], info["selection"], len(cands), sum(1 for c in cands if c.get("static")),
                         sum(1 for c in cands if c.get("usable")), len(info["patches"]),
                         f"{info['patch_size'][0]}×{info['patch_size'][1]}"))
        body.append(table(["snow clip", "boxes", "candidates", "static", "usable", "chosen", "patch size"],
                          prow, left=2))

    pairs_files = [Path(f) for f in files if f.endswith("manifest.parquet")]
    if pairs_files:
        examples = example_rows(summary, pq.read_table(pairs_files[0]), n_examples, root)
        if examples:
            body.append("<h3>Examples (as the paper's Fig. 2): mask | clean | composed</h3>")
            for caption, m, c, s in examples:
                figs = [img(png_data_uri(m, width), "mask", "mask M_t (positive part)"),
                        img(png_data_uri(c, width), "clean", "clean I_GT"),
                        img(png_data_uri(s, width), "composed", "composed I_snow")]
                body.append(f'<p class="note">{esc(caption)}</p><div class="strip">{"".join(figs)}</div>')
    return section("Paired dataset (pseudo ground truth)", "".join(body), "dataset")
