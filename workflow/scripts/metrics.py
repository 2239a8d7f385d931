"""Rule `metrics`: every metric of one sequence × method (see workflow/rules/metrics.smk)."""
import json

from marinesnow import logs
from marinesnow.metrics.evaluate import MetricsOptions, evaluate

with logs.rule(snakemake) as log:
    inp, out, wc = snakemake.input, snakemake.output, snakemake.wildcards
    opts = MetricsOptions.from_config({**dict(snakemake.params.options), "threads": snakemake.threads},
                                      seed=int(snakemake.params.seed))
    clip = json.loads(open(inp.sidecar).read())
    # the delivered clean twin is measured as a method ('clean_delivered'), not a reference
    gt = {key: inp[key] for key in snakemake.params.ground_truth if key != "clean_delivered"}
    first = int(clip["first_frame_index"])
    whole = wc.method in ("clean", "clean_delivered")  # the twin is the whole recording: cut it
    res = evaluate(inp.video, out.metrics.rsplit("/", 1)[0], opts, gt_files=gt, first_frame=first,
                   input_video=inp.snowy, skip=first if whole else 0,
                   count=int(clip["frame_count"]) if whole else 0,
                   labels={"sequence": wc.sequence, "method": wc.method})
    m = res["metrics"]
    log.info("%s / %s: %.0f keypoints/frame, %.0f inlier matches/pair, %d/%d SfM images, %d dense points",
             wc.method, wc.sequence, m["keypoints_per_frame"], m["matches_inlier_per_pair"] or 0,
             m["sfm_registered"], m["sfm_images"], m["dense_points"])
