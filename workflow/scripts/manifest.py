"""Rule `manifest`: the seeded composition plan from clip metadata (no pixels)."""
from marinesnow import logs
from marinesnow.dataset.manifest import build_dataset_manifest

with logs.rule(snakemake) as log:
    p = snakemake.params
    summary = build_dataset_manifest(
        dict(zip(p.clean_ids, snakemake.input.clean)),
        dict(zip(p.snow_ids, snakemake.input.masks)),
        p.dataset, p.seed, p.stores,
        snakemake.output.manifest, snakemake.output.sequences, snakemake.output.summary,
    )
    for split, s in summary["splits"].items():
        log.info("%s: %d sequences, %d pairs, sizes %s", split, s["sequences"], s["pairs"], ", ".join(s["sizes"]))
