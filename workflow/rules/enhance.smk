# Stage: enhance every evaluation sequence with every configured method.

ENHANCE = config["enhance"]
# every method's settings checked against its kind's schema, defaults filled in (the same
# settings `marinesnow enhance --set` builds)
METHODS = {m: method_settings(m, spec) for m, spec in ENHANCE["methods"].items()}
for _spec in METHODS.values():
    if _spec["kind"] == "model":
        _spec.setdefault("checkpoint", "results/train/model.pt")  # the train rule's model


def method_kind(method):
    return METHODS[method]["kind"]


def enhance_inputs(wildcards):
    inputs = {"video": f"results/clips/eval/{wildcards.sequence}.mkv"}
    if method_kind(wildcards.method) == "model":
        inputs["checkpoint"] = METHODS[wildcards.method]["checkpoint"]
    return inputs


def enhanced_videos():
    return expand("results/enhanced/{method}/{sequence}.mkv", method=METHODS,
                  sequence=config["eval_sequences"])


def _enhance_outputs():
    out = {"video": "results/enhanced/{method}/{sequence}.mkv",
           "stats": "results/enhanced/{method}/{sequence}.json"}
    if ENHANCE["preview"]:
        out["preview"] = "results/enhanced/{method}/{sequence}.preview.mp4"
    if ENHANCE["stills"]:
        out["stills"] = directory("results/enhanced/{method}/{sequence}.stills")
    return out


rule enhance:
    input:
        unpack(enhance_inputs),
    output:
        **_enhance_outputs(),
    params:
        method=lambda wc: METHODS[wc.method],
        stills=ENHANCE["stills"],
    log:
        "results/logs/enhance/{method}/{sequence}.log",
    benchmark:
        "results/benchmarks/enhance/{method}/{sequence}.tsv",
    threads: ENHANCE["threads"]
    wildcard_constraints:
        method="|".join(METHODS),
        sequence="|".join(config["eval_sequences"]) or "NONE",
    resources:
        mem_mb=4000,
        runtime=120,
        # a cluster executor asks for a GPU only for a model method configured on CUDA
        gpu=lambda wc: int(method_kind(wc.method) == "model"
                           and str(METHODS[wc.method].get("device", "")).startswith("cuda")),
    script:
        "../scripts/enhance.py"


REPORT_SECTIONS["enhance"] = [f.replace(".mkv", ".json") for f in enhanced_videos()]
