"""Report section: training — the loss curve, validation PSNR against the snowy input, and the
final figures (from ``results/train/log.csv`` and ``summary.json``)."""

from __future__ import annotations

import json
from pathlib import Path

from ..train.log import read_log
from .layout import esc, figure_uri, fmt, pyplot, section, table


def _curve_png(rows: list[dict]) -> str:
    plt = pyplot()
    steps = [r["step"] for r in rows]
    loss = [r["loss"] for r in rows]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.2), dpi=100)
    ax[0].plot(steps, loss, lw=0.6, color="#9db4c0", label="per step")
    k = max(1, len(loss) // 50)
    if k > 1:  # a running mean over about 2% of the run
        sm = [sum(loss[max(0, i - k + 1): i + 1]) / len(loss[max(0, i - k + 1): i + 1]) for i in range(len(loss))]
        ax[0].plot(steps, sm, lw=1.4, color="#0b3a53", label=f"mean of {k}")
    ax[0].set_xlabel("step")
    ax[0].set_ylabel("L1 loss (on [-1, 1])")
    ax[0].set_yscale("log")
    ax[0].legend(frameon=False, fontsize=8)
    val = [r for r in rows if r.get("val_psnr") is not None]
    if val:
        ax[1].plot([r["step"] for r in val], [r["val_psnr"] for r in val], "o-", color="#0b3a53", ms=3,
                   label="model")
        ax[1].plot([r["step"] for r in val], [r["input_psnr"] for r in val], "--", color="#c0504d",
                   label="snowy input")
        ax[1].set_xlabel("step")
        ax[1].set_ylabel("test-split PSNR (dB)")
        ax[1].legend(frameon=False, fontsize=8)
    else:
        ax[1].set_axis_off()
    for a in ax:
        a.grid(alpha=0.3)
    fig.tight_layout()
    return figure_uri(fig, width=None)


def _fmt(v, nd=2) -> str:
    return fmt(v, f"{{:.{nd}f}}")


def _alignment(stats: dict) -> str:
    """One line: the mean absolute offset of each alignment DCN on the first test item, flagged
    where one diverged (models.diagnostics: over BasicSR's 50 px, the DCN aligns nothing)."""
    order = ["level 2", "level 1", "level 0", "cascade"]  # coarse to fine, as they run (the JSON sorts its keys)
    stats = dict(sorted(stats.items(), key=lambda kv: order.index(kv[0]) if kv[0] in order else len(order)))
    bad = [k for k, v in stats.items() if v.get("diverged")]
    parts = ", ".join(f'{esc(k)} {v["mean_abs_offset_px"]:.1f} px ({100 * v["open_taps"]:.0f} % of taps open)'
                      for k, v in stats.items())
    verdict = (f" <b>{esc(', '.join(bad))} diverged</b> (over BasicSR's threshold): it no longer aligns "
               "at that level." if bad else "")
    return (f'<p class="{"verdict bad" if bad else "note"}">Alignment, mean |offset| of each deformable '
            f'convolution on the first test item: {parts}.{verdict}</p>')


def render(files: list[str], ctx) -> str:
    log_csv = next((Path(f) for f in files if f.endswith(".csv")), None)
    summary = next((Path(f) for f in files if f.endswith(".json")), None)
    s = json.loads(summary.read_text()) if summary and summary.exists() else {}
    rows = read_log(log_csv) if log_csv and log_csv.exists() else []
    body = []
    if s:
        mins = s.get("train_seconds", 0) / 60
        body.append(
            f'<p class="note">BVI-Mamba, preset <code>{esc(s.get("preset"))}</code>, '
            f'{s.get("parameters", 0):,} parameters; {s.get("steps")} steps ({_fmt(s.get("epochs"), 1)} epochs over '
            f'{s.get("training_pairs")} pairs) in {mins:.1f} min on {esc(s.get("device"))}'
            f'{" × " + str(s["processes"]) if s.get("processes", 1) > 1 else ""}, '
            f'{_fmt(s.get("median_samples_per_s"))} pairs/s. L1 loss, Adam.</p>')
        if "val_psnr" in s:
            body.append(table(
                ["test split", "PSNR (dB)", "SSIM"],
                [("snowy input", _fmt(s["input_psnr"]), _fmt(s["input_ssim"], 4)),
                 ("BVI-Mamba", _fmt(s["val_psnr"]), _fmt(s["val_ssim"], 4)),
                 ("gain", f"{s['val_psnr'] - s['input_psnr']:+.2f}", f"{s['val_ssim'] - s['input_ssim']:+.4f}")]))
        if s.get("alignment_offsets"):
            body.append(_alignment(s["alignment_offsets"]))
    if rows:
        body.append(f'<img src="{_curve_png(rows)}" alt="training curves" style="max-width:100%">')
    if not body:
        body.append('<p class="note">No training outputs.</p>')
    return section("Training", "".join(body), "train")
