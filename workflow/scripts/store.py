"""Rule `frame_store`: decode one clean clip into a memory-mappable .npy (random access)."""
import json

from marinesnow import logs
from marinesnow.dataset.store import build_frame_store

with logs.rule(snakemake) as log:
    meta = json.loads(open(snakemake.input.sidecar).read())
    info = build_frame_store(snakemake.input.clip, snakemake.output.store, expected_frames=meta["frame_count"])
    log.info("%s: %d frames %dx%d, %.1f MB", info["path"], info["frames"], info["width"], info["height"],
             info["bytes"] / 1e6)
