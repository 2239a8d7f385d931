# Stage 1: cut the configured clips out of the recordings, frame-exact and lossless.


def _clip_outputs():
    out = {
        "clip": "results/clips/{kind}/{clip}.mkv",
        "sidecar": "results/clips/{kind}/{clip}.json",
    }
    if config["clips"]["preview"]:
        out["preview"] = "results/clips/{kind}/{clip}.preview.mp4"
    return out


rule clips:
    input:
        recording=lambda wc: clip_of(wc).path,
    output:
        **_clip_outputs(),
    params:
        start=lambda wc: str(clip_of(wc).start),
        end=lambda wc: str(clip_of(wc).end),
        fps=lambda wc: clip_of(wc).fps,
    log:
        "results/logs/clips/{kind}/{clip}.log",
    benchmark:
        "results/benchmarks/clips/{kind}/{clip}.tsv",
    resources:
        mem_mb=2000,
        runtime=30,
    script:
        "../scripts/extract_clip.py"


REPORT_SECTIONS["clips"] = clip_outputs() + [f"{c.stem}.json" for c in CLIPS.values()]
