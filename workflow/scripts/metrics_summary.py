"""Rule `metrics_summary`: one table of every sequence × method (see workflow/rules/metrics.smk)."""
from marinesnow import logs
from marinesnow.metrics.summary import write_summary

with logs.rule(snakemake) as log:
    df = write_summary(list(snakemake.input.metrics), snakemake.output.csv, snakemake.output.json)
    log.info("%d rows (%d sequences × %d methods)", len(df), df["sequence"].nunique(), df["method"].nunique())
