"""Rule `simulate`: render one synthetic recording (see workflow/rules/simulate.smk)."""
from pathlib import Path

import cv2

from marinesnow import logs
from marinesnow.sim import simulate_recording

cv2.setNumThreads(snakemake.threads)  # the rule's share of the cores, not all of them

with logs.rule(snakemake) as log:
    out_dir = Path(snakemake.output.video).parent
    meta = simulate_recording(dict(snakemake.params.spec), out_dir, snakemake.params.name)
    log.info("%s: %d frames %dx%d, %.1f visible particles per frame", out_dir, meta["frame_count"],
             meta["width"], meta["height"], meta["visible_particles_mean"])
