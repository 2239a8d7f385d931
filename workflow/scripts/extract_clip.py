"""Rule `clips`: cut one configured clip (see workflow/rules/clips.smk)."""
from fractions import Fraction

from marinesnow import logs
from marinesnow.clips.extract import extract_clip

with logs.rule(snakemake) as log:
    out = snakemake.output
    meta = extract_clip(
        snakemake.input.recording,
        Fraction(snakemake.params.start),
        Fraction(snakemake.params.end),
        out.clip,
        fps=snakemake.params.fps,
        preview=out.get("preview"),
        sidecar=out.sidecar,
    )
    log.info("%s: %d frames %dx%d from %s [%s, %s)", out.clip, meta["frame_count"], meta["width"],
             meta["height"], meta["source"], meta["start_hms"], meta["end_hms"])
