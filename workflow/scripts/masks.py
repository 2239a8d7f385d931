"""Rule `masks`: static patches, exact temporal medians and snow masks of one snow clip."""
import json

from marinesnow import logs
from marinesnow.masks.snow import MaskSettings, build_masks

with logs.rule(snakemake) as log:
    clip_id = snakemake.wildcards.clip
    info = build_masks(
        snakemake.input.clip,
        json.loads(open(snakemake.input.sidecar).read()),
        snakemake.params.patches,
        MaskSettings.from_config(snakemake.params.settings),
        snakemake.output.masks,
        snakemake.output.info,
        snakemake.output.median,
        clip_id,
    )
    for p in info["patches"]:
        s = p["stats"]
        leak = s["leakage_rms_mean"]
        log.info("%s %s: snow %.3f%% of pixels, %.1f particles/frame, leakage RMS %s", p["id"], p["box"],
                 100 * s["snow_fraction_mean"], s["particles_mean"], "n/a" if leak is None else f"{leak:.2f}")
