"""Rule `report`: build results/report.html from the outputs each stage registered."""
from marinesnow import logs
from marinesnow.report import build_report

with logs.rule(snakemake) as log:
    sections = {name: list(snakemake.input[name]) if isinstance(snakemake.input[name], list)
                else [snakemake.input[name]] for name in snakemake.params.sections}
    build_report(sections, snakemake.output[0], config=snakemake.params.config,
                 options=snakemake.params.report)
    log.info("wrote %s", snakemake.output[0])
