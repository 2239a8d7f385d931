# Stage: enhance every evaluation sequence with every configured method.

ENHANCE = config["enhance"]
# every method's settings checked against its kind's schema, defaults filled in (the same
# settings `marinesnow enhance --set` builds)
METHODS = {m: method_settings(m, spec) for m, spec in ENHANCE["methods"].items()}
for _spec in METHODS.values():
    if _spec["kind"] == "model":
        _spec.setdefault("checkpoint", "results/train/model.pt")  # the train rule's model


rule enhance:
    input:
        unpack(enhance_inputs),
    output:
        **_enhance_outputs(),
    log:
        "results/logs/enhance/{method}/{sequence}.log",
    benchmark:
        "results/benchmarks/enhance/{method}/{sequence}.tsv"
    wildcard_constraints:
        method="|".join(METHODS),
        sequence="|".join(config["eval_sequences"]) or "NONE",
    priority: chain_priority
    conda:
        "../envs/marinesnow.yaml"
    threads: ENHANCE["threads"]
    resources:
        mem_mb=4000,
        runtime=120,
        # a cluster executor asks for a GPU only for a model method configured on CUDA
        gpu=lambda wc: int(
            method_kind(wc.method) == "model" and str(METHODS[wc.method].get("device", "")).startswith("cuda")
        ),
    params:
        method=lambda wc: METHODS[wc.method],
        stills=ENHANCE["stills"],
        # overlay boxes left as they are (enhance.keep or the sequence's own keep), and their key
        keep=lambda wc: keep_boxes(config, wc.sequence)[0],
        keep_where=lambda wc: keep_boxes(config, wc.sequence)[1],
    script:
        "../scripts/enhance.py"


REPORT_SECTIONS["enhance"] = [f.replace(".mkv", ".json") for f in enhanced_videos()]
