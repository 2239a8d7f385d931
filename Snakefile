# marinesnow: marine snow removal with internally generated pseudo ground truth.
#   snakemake -j2 results/report.html      (the embedded demo: config/config.yaml)
# Thin on purpose: the stages live in workflow/rules/, the code in src/marinesnow/.
import sys

from snakemake.utils import min_version

from marinesnow.config import load_yaml
from marinesnow.errors import UserError

min_version("9.0")


# The embedded default, unless the command line names config files (--configfile
# config/paper.yaml): those replace it rather than being merged into the demo's recordings.
if not workflow.overwrite_configfiles:
    # Snakemake's reader names neither the file nor the line of a YAML syntax error: ours does
    try:
        load_yaml("config/config.yaml")
    except UserError as err:
        print(f"marinesnow: config error: {err}", file=sys.stderr)
        sys.exit(2)  # the marinesnow commands' status for bad input (Snakemake lets SystemExit through)

    configfile: "config/config.yaml"


include: "workflow/rules/common.smk"
include: "workflow/rules/simulate.smk"
include: "workflow/rules/clips.smk"
include: "workflow/rules/masks.smk"
include: "workflow/rules/dataset.smk"
include: "workflow/rules/train.smk"
include: "workflow/rules/enhance.smk"
include: "workflow/rules/metrics.smk"
include: "workflow/rules/report.smk"


rule all:
    default_target: True
    input:
        "results/report.html",


include: "workflow/rules/phases.smk"  # phase_<name> targets for dvc.yaml
