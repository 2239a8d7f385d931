"""Rule `enhance`: one evaluation sequence through one method (see workflow/rules/enhance.smk)."""
from marinesnow import logs
from marinesnow.enhance.sequence import enhance_sequence

with logs.rule(snakemake) as log:
    # One job, its own cores: more BLAS/OpenMP threads than cores (two jobs side by side)
    # makes torch and OpenCV spin and slows both down many times.
    import cv2
    import torch

    torch.set_num_threads(snakemake.threads)
    cv2.setNumThreads(snakemake.threads)
    out = snakemake.output
    stats = enhance_sequence(snakemake.wildcards.method, dict(snakemake.params.method), snakemake.input.video,
                             out.video, out.stats, checkpoint=snakemake.input.get("checkpoint"),
                             preview=out.get("preview"), stills_dir=out.get("stills"),
                             stills=snakemake.params.stills, keep=snakemake.params.keep,
                             keep_where=snakemake.params.keep_where)
    log.info("%s: %d frames at %.2f fps", out.video, stats["frames"], stats["fps_processed"])
