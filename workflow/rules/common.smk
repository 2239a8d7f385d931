# Config validation, input functions and the registry of report inputs, shared by all stages.
import sys

from snakemake.utils import validate

from marinesnow import config as msconfig
from marinesnow.enhance.registry import method_settings
from marinesnow.errors import UserError

CONFIG_SOURCE = workflow.configfiles[-1] if workflow.configfiles else "config"
SCHEMA = "../schemas/config.schema.yaml"

# One clear line naming the key and the reason, instead of a schema dump.
try:
    msconfig.check_config(config, workflow.source_path(SCHEMA), source=CONFIG_SOURCE)
    validate(config, SCHEMA)  # fills in the schema's defaults
    for _m, _spec in config["enhance"]["methods"].items():
        method_settings(_m, _spec, where=f"{CONFIG_SOURCE}: key enhance.methods.{_m}")
except UserError as err:
    sys.exit(f"marinesnow: config error: {err}")

CLIPS = {(c.kind, c.id): c for c in msconfig.clips(config)}
CLIP_KINDS = sorted({kind for kind, _ in CLIPS} | set(msconfig.CLIP_SECTIONS.values()))

# Each stage adds the files its report section reads: REPORT_SECTIONS[name] = [paths].
# The report rule (report.smk, included last) takes them all as named inputs.
REPORT_SECTIONS = {}


wildcard_constraints:
    kind="|".join(msconfig.CLIP_SECTIONS.values()),
    clip=r"[A-Za-z0-9][A-Za-z0-9_.-]*",


def clip_of(wildcards):
    try:
        return CLIPS[(wildcards.kind, wildcards.clip)]
    except KeyError:
        raise ValueError(f"no {wildcards.kind} clip named {wildcards.clip!r} in the config")


def clip_outputs(kind=None):
    """The lossless clip files of every configured clip (of one kind)."""
    return [f"{c.stem}.mkv" for c in CLIPS.values() if kind is None or c.kind == kind]
