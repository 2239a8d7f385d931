# Stage: snow masks. Per snow clip: static patch boxes (configured, or found by 'auto'), the
# exact temporal median of each patch, and M_t = I_t - I_med (signed int16, lossless).


def snow_clip_ids():
    return [c.id for c in CLIPS.values() if c.kind == "snow"]


def mask_outputs(name):
    """One output of the masks rule for every snow clip (name: masks | info | median)."""
    return expand(f"results/masks/{{clip}}/{name}{'.json' if name == 'info' else '.npy'}", clip=snow_clip_ids())


rule masks:
    input:
        clip="results/clips/snow/{clip}.mkv",
        sidecar="results/clips/snow/{clip}.json",
    output:
        masks="results/masks/{clip}/masks.npy",
        info="results/masks/{clip}/info.json",
        median="results/masks/{clip}/median.npy",
    params:
        patches=lambda wc: CLIPS[("snow", wc.clip)].patches,
        settings=config["masks"],
    log:
        "results/logs/masks/{clip}.log",
    benchmark:
        "results/benchmarks/masks/{clip}.tsv",
    wildcard_constraints:
        clip=r"[A-Za-z0-9][A-Za-z0-9_.-]*",
    resources:
        mem_mb=config["masks"]["memory_mb"] + 1500,
        runtime=60,
    script:
        "../scripts/masks.py"
