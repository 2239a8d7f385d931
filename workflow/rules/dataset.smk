# Stage: the pseudo-ground-truth paired dataset. A seeded composition plan (manifest, from
# clip metadata only), random-access frame stores of the clean clips, and (on request) the
# pairs as PNG files. Needs masks.smk (included before this file).


#: Everything a consumer of the dataset (training, materialize, the report) reads.
DATASET_FILES = {
    "summary": "results/dataset/summary.json",
    "manifest": "results/dataset/manifest.parquet",
    "sequences": "results/dataset/sequences.parquet",
    "stores": [store_path(c) for c in clean_clip_ids()],
    "masks": mask_outputs("masks"),
}


rule frame_store:
    input:
        clip="results/clips/clean/{clip}.mkv",
        sidecar="results/clips/clean/{clip}.json",
    output:
        store="results/store/clean/{clip}.npy",
    log:
        "results/logs/store/{clip}.log",
    benchmark:
        "results/benchmarks/frame_store/{clip}.tsv"
    wildcard_constraints:
        clip=r"[A-Za-z0-9][A-Za-z0-9_.-]*",
    priority: CHAIN_PRIORITY
    conda:
        "../envs/marinesnow.yaml"
    resources:
        mem_mb=1000,
        runtime=30,
    script:
        "../scripts/store.py"


rule manifest:
    input:
        clean=expand("results/clips/clean/{clip}.json", clip=clean_clip_ids()),
        masks=mask_outputs("info"),
    output:
        manifest=DATASET_FILES["manifest"],
        sequences=DATASET_FILES["sequences"],
        summary=DATASET_FILES["summary"],
    log:
        "results/logs/dataset/manifest.log",
    benchmark:
        "results/benchmarks/manifest.tsv"
    priority: CHAIN_PRIORITY
    conda:
        "../envs/marinesnow.yaml"
    resources:
        mem_mb=1000,
        runtime=10,
    params:
        dataset=config["dataset"],
        seed=config["seed"],
        clean_ids=clean_clip_ids(),
        snow_ids=snow_clip_ids(),
        stores={
            "clean": {c: store_path(c) for c in clean_clip_ids()},
            "masks": {c: f"results/masks/{c}/masks.npy" for c in snow_clip_ids()},
        },
    message:
        f"composition plan (manifest): {_dataset_plan()}"
    script:
        "../scripts/manifest.py"


rule dataset:
    """All of the dataset: manifest, frame stores and masks (a convenience target)."""
    input:
        **DATASET_FILES,


rule materialize:
    """The pairs of one split as PNG files (not part of `all`): results/dataset/pairs/{split}/."""
    input:
        **DATASET_FILES,
    output:
        directory("results/dataset/pairs/{split}"),
    log:
        "results/logs/dataset/materialize_{split}.log",
    benchmark:
        "results/benchmarks/materialize/{split}.tsv"
    wildcard_constraints:
        split="train|test",
    conda:
        "../envs/marinesnow.yaml"
    resources:
        mem_mb=2000,
        runtime=60,
    params:
        frames=config["dataset"]["frames"],
        crop=lambda wc: config["dataset"]["test_crop"] if wc.split == "test" else None,
    script:
        "../scripts/materialize.py"


# A dataset needs clean clips and snow clips; configs without either (e.g. evaluation only)
# build none, train nothing, and the report has no dataset or training section.
HAS_DATASET = bool(clean_clip_ids() and snow_clip_ids())
if HAS_DATASET:
    REPORT_SECTIONS["dataset"] = (
        [DATASET_FILES["summary"], DATASET_FILES["manifest"], DATASET_FILES["sequences"]]
        + DATASET_FILES["stores"]
        + DATASET_FILES["masks"]
        + mask_outputs("info")
    )
