"""Report section: which weights ran, and how they do on footage they never trained on.

From the shipped weights' JSON (``resources/weights/<preset>.json``): its sha256, the command
that rebuilt it, its validation figures and the out-of-domain check (held-out real SUBVO
frames and re-palettised renders with composited snow; PSNR against clean and the change
outside snow, per item).
"""

from __future__ import annotations

import json
from pathlib import Path

from ..metrics.ood import SNOW_FREE_CHANGED_MAX
from .layout import esc, fmt, section, table


def render(files: list[str], ctx) -> str:
    meta = next((Path(f) for f in files if f.endswith(".json") and Path(f).exists()), None)
    if meta is None:
        return section("Weights and out of domain", '<p class="note">No shipped weights.</p>', "weights")
    info = json.loads(meta.read_text())
    train = (ctx.config.get("train") or {})
    init = train.get("init")
    ran = (f"The demo's model was fine-tuned from <code>{esc(meta.with_suffix('.pt').name)}</code>"
           if init == "shipped" else f"The demo's model started from {esc(init or 'scratch')}")
    o = info.get("out_of_domain") or {}
    parent = info.get("init") if isinstance(info.get("init"), dict) else {}
    steps = f'{parent["steps"]} + {info.get("steps")}' if parent.get("steps") else info.get("steps")  # two stages
    body = [f'<p class="note">{ran} (sha256 <code>{esc(info.get("sha256", "")[:16])}</code>, '
            f'{steps} pre-training steps on {esc(str(info.get("device")))}; rebuilt by '
            f'<code>{esc(info.get("command", ""))}</code>).</p>',
            f'<p class="verdict{"" if (o.get("min_psnr_gain_db") or -1) >= 0 and (o.get("mean_colour_shift") or 9) <= 2 else " bad"}">'
            f'Out of domain, the recipe\'s validation set ({o.get("items")} windows never trained on): mean PSNR gain '
            f'{fmt(o.get("mean_psnr_gain_db"), "{:+.2f}")} dB (worst {fmt(o.get("min_psnr_gain_db"), "{:+.2f}")}), '
            f'mean colour shift off the snow {fmt(o.get("mean_colour_shift"), "{:.2f}")} grey levels '
            f'(bars: never worse, mean ≥ +2 dB, shift ≤ 2).</p>']
    t = (info.get("test_ood") or {}).get("strength_1.0")
    if t:  # the bars' own sets (tests/metrics/test_ood.py: SUBVO in five waters, heavier snow)
        ok = t["min_psnr_gain_db"] >= 0 and t["mean_psnr_gain_db"] >= 2 and t["mean_colour_shift"] <= 2
        body.append(f'<p class="verdict{"" if ok else " bad"}">On the test\'s out-of-domain set '
                    f'(<code>tests/metrics/test_ood.py</code>, {t["items"]} windows of real SUBVO frames in five '
                    f'waters): mean PSNR gain {t["mean_psnr_gain_db"]:+.2f} dB (worst {t["min_psnr_gain_db"]:+.2f}), '
                    f'mean colour shift {t["mean_colour_shift"]:.2f} (the same bars).</p>')
    free, real = info.get("snow_free"), info.get("snow_free_real")
    if free:
        judged = real or free
        ok = judged["max_changed"] <= SNOW_FREE_CHANGED_MAX
        what = "Real snow-free frames of the same sources" if real else "Snow-free frames of the same sources"
        body.append(f'<p class="verdict{"" if ok else " bad"}">{what} '
                    f'({judged["items"]} windows, nothing added): {judged["max_changed"]:.3%} of a frame changed by more '
                    f'than 10 grey levels at worst ({judged["mean_changed"]:.3%} mean), PSNR against the input '
                    f'{judged["min_psnr_vs_input"]:.1f} dB at worst (bar: at most {SNOW_FREE_CHANGED_MAX:.2%} '
                    f'changed: off the snow a model changes nothing).</p>')
        if real:
            body.append(f'<p class="note">With the rendered clean clips too ({free["items"]} windows): '
                        f'{free["max_changed"]:.3%} at worst. Those clips are minimal-snow references that carry '
                        'their recording\'s light snow, so what changes there may be a flake removed.</p>')
    else:
        body.append('<p class="note">These weights\' JSON predates the snow-free check (their change on frames '
                    'without snow was not recorded).</p>')
    rows = info.get("out_of_domain_items") or []
    body.append(table(["source", "input PSNR", "output PSNR", "input SSIM", "output SSIM", "off-snow PSNR vs input",
                       "colour shift"],
                      [[esc(r["source"]), fmt(r["input_psnr"], "{:.2f}"), fmt(r["output_psnr"], "{:.2f}"),
                        fmt(r["input_ssim"], "{:.4f}"), fmt(r["output_ssim"], "{:.4f}"),
                        fmt(r["psnr_off_snow"], "{:.1f}"), fmt(r["colour_shift"], "{:.2f}")] for r in rows], left=1))
    return section("Weights and out of domain", "".join(body), "weights")
