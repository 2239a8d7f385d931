# Stage: snow masks. Per snow clip: static patch boxes (configured, or found by 'auto'), the
# exact temporal median of each patch, and M_t = I_t - I_med (signed int16, lossless).


rule masks:
    input:
        clip="results/clips/snow/{clip}.mkv",
        sidecar="results/clips/snow/{clip}.json",
    output:
        masks="results/masks/{clip}/masks.npy",
        info="results/masks/{clip}/info.json",
        median="results/masks/{clip}/median.npy",
    log:
        "results/logs/masks/{clip}.log",
    benchmark:
        "results/benchmarks/masks/{clip}.tsv"
    wildcard_constraints:
        clip=r"[A-Za-z0-9][A-Za-z0-9_.-]*",
    priority: CHAIN_PRIORITY
    conda:
        "../envs/marinesnow.yaml"
    resources:
        mem_mb=config["masks"]["memory_mb"] + 1500,
        runtime=60,
    params:
        patches=lambda wc: CLIPS[("snow", wc.clip)].patches,
        settings=config["masks"],
    script:
        "../scripts/masks.py"
