"""Rule `materialize`: the pairs of one split as PNG files (snowy/clean per sequence)."""
from marinesnow import logs
from marinesnow.dataset.pairs import materialize

with logs.rule(snakemake) as log:
    n = materialize(snakemake.input.summary, snakemake.wildcards.split, snakemake.output[0],
                    crop=snakemake.params.crop)
    log.info("wrote %d pairs to %s", n, snakemake.output[0])
