# Stage 1: cut the configured clips out of the recordings, frame-exact and lossless.


rule clips:
    input:
        recording=lambda wc: clip_of(wc).path,
    output:
        **_clip_outputs(),
    log:
        "results/logs/clips/{kind}/{clip}.log",
    benchmark:
        "results/benchmarks/clips/{kind}/{clip}.tsv"
    priority: CHAIN_PRIORITY
    conda:
        "../envs/marinesnow.yaml"
    resources:
        mem_mb=2000,
        runtime=30,
    params:
        start=lambda wc: str(clip_of(wc).start),
        end=lambda wc: str(clip_of(wc).end),
        fps=lambda wc: clip_of(wc).fps,
    script:
        "../scripts/extract_clip.py"


REPORT_SECTIONS["clips"] = clip_outputs() + [f"{c.stem}.json" for c in CLIPS.values()]
