# Config validation, input functions and the registry of report inputs, shared by all stages.
import os
import sys
from pathlib import Path

from snakemake.utils import validate

from marinesnow import config as msconfig
from marinesnow.config import keep_boxes
from marinesnow.enhance.registry import method_settings
from marinesnow.errors import UserError

CONFIG_SOURCE = workflow.configfiles[-1] if workflow.configfiles else "config"
SCHEMA = "../schemas/config.schema.yaml"

# One clear line naming the key and the reason, instead of a schema dump.
try:
    for _f in workflow.configfiles:  # Snakemake's YAML reader keeps the last of a duplicate key
        msconfig.load_yaml(_f)
    msconfig.check_config(config, workflow.source_path(SCHEMA), source=CONFIG_SOURCE)
    validate(config, SCHEMA)  # fills in the schema's defaults
    for _m, _spec in config["enhance"]["methods"].items():
        method_settings(_m, _spec, where=f"{CONFIG_SOURCE}: key enhance.methods.{_m}")
    # what a dry run can know: recordings exist, clips lie within them, boxes inside the frame
    msconfig.check_plan(config, source=CONFIG_SOURCE, cache_path=".snakemake/marinesnow/probe-cache.json")
except UserError as err:
    # exit status 2 as the marinesnow commands: Snakemake turns an exception into status 1, but
    # lets SystemExit through (the API's context managers still clean up; nothing is locked yet)
    print(f"marinesnow: config error: {err}", file=sys.stderr)
    sys.exit(2)


def config_stamp(path="results/config.sha256", report="results/report.html"):
    """A file holding this config's hash, rewritten only when the hash changes.

    Snakemake 9 plans a job whose output exists only for a newer input or for a change its
    metadata store (.snakemake/metadata) records: a new evaluation sequence adds inputs to the
    existing report, and without that store (a fresh clone after `dvc pull`, results copied
    from a cluster, `rm -rf .snakemake`) nothing noticed, so nothing ran. The report takes this
    file as an input, so another config makes it newer than the report: the report and every
    missing output it needs are planned whatever metadata exists, and outputs of another
    config never pass for this one's. The page records the hash it was built from: when that is
    this config's, the stamp is dated before the page (a dry run of another config, or a fresh
    clone of results this config made, plans nothing)."""
    from marinesnow.outputs import atomic_output
    from marinesnow.report import recorded_config_hash

    digest = msconfig.config_hash(config)
    p = Path(path)
    if not p.is_file() or p.read_text().strip() != digest:
        with atomic_output(p) as tmp:
            tmp.write_text(f"{digest}\n")
    if recorded_config_hash(report) == digest:
        t = os.stat(report).st_mtime - 1
        if p.stat().st_mtime > t:
            os.utime(p, (t, t))
    return path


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


# ---------------------------------------------------------------- simulate (simulate.smk)


def sim_spec(wildcards):
    try:
        return SIM_RECORDINGS[wildcards.sim]
    except KeyError:
        raise ValueError(
            f"no simulate.recordings.{wildcards.sim} in the config (known: {', '.join(SIM_RECORDINGS) or 'none'})"
        )


# ---------------------------------------------------------------- clips (clips.smk)


def _clip_outputs():
    out = {
        "clip": "results/clips/{kind}/{clip}.mkv",
        "sidecar": "results/clips/{kind}/{clip}.json",
    }
    if config["clips"]["preview"]:
        out["preview"] = "results/clips/{kind}/{clip}.preview.mp4"
    return out


# ---------------------------------------------------------------- masks (masks.smk)


def snow_clip_ids():
    return [c.id for c in CLIPS.values() if c.kind == "snow"]


def mask_outputs(name):
    """One output of the masks job of every snow clip (name: masks | info | median)."""
    return expand(f"results/masks/{{clip}}/{name}{'.json' if name == 'info' else '.npy'}", clip=snow_clip_ids())


# ---------------------------------------------------------------- dataset (dataset.smk)


def clean_clip_ids():
    return [c.id for c in CLIPS.values() if c.kind == "clean"]


def store_path(clip):
    return f"results/store/clean/{clip}.npy"


def _dataset_plan():
    """What the manifest job composes, in words (shown by `snakemake -n`)."""
    splits = config["dataset"]["splits"]
    lengths = sorted({s["length"] for s in splits.values()})
    counts = " + ".join(f"{s['sequences']} {name}" for name, s in splits.items())
    return (
        f"{counts} sequences of {' / '.join(map(str, lengths))} frames from "
        f"{len(clean_clip_ids())} clean clips and the snow masks of {len(snow_clip_ids())} snow clips"
    )


# ---------------------------------------------------------------- enhance (enhance.smk)


def method_kind(method):
    return METHODS[method]["kind"]


# The model's chain (training material -> train -> the model's enhancement -> its metrics) is the
# DAG's longest; its jobs go first whenever they are ready, so that the baselines' metrics fill
# the cores around it rather than the chain starting after them and running alone at the end
# (2026-12-25, fresh demo run without priorities: train started at 358 s of 607).
CHAIN_PRIORITY = 500


def chain_priority(wildcards):
    """CHAIN_PRIORITY for a job of the model's chain: a model method's enhance and metrics jobs."""
    method = METHODS.get(wildcards.method)  # None for the ceilings (clean, clean_delivered)
    return CHAIN_PRIORITY if method is not None and method["kind"] == "model" else 0


def enhance_inputs(wildcards):
    inputs = {"video": f"results/clips/eval/{wildcards.sequence}.mkv"}
    if method_kind(wildcards.method) == "model":
        inputs["checkpoint"] = METHODS[wildcards.method]["checkpoint"]
    return inputs


def enhanced_videos():
    return expand("results/enhanced/{method}/{sequence}.mkv", method=METHODS, sequence=config["eval_sequences"])


def _enhance_outputs():
    out = {"video": "results/enhanced/{method}/{sequence}.mkv", "stats": "results/enhanced/{method}/{sequence}.json"}
    if ENHANCE["preview"]:
        out["preview"] = "results/enhanced/{method}/{sequence}.preview.mp4"
    if ENHANCE["stills"]:
        out["stills"] = directory("results/enhanced/{method}/{sequence}.stills")
    return out


# ---------------------------------------------------------------- metrics (metrics.smk)


def metrics_video(method, sequence):
    """Method 'none' is the evaluation clip itself, a ceiling ('clean', 'clean_delivered') its clean
    twin; any other its enhanced video."""
    if method == "none":
        return f"results/clips/eval/{sequence}.mkv"
    if method in CEILINGS:
        return _ground_truth_files(sequence)[method]
    return f"results/enhanced/{method}/{sequence}.mkv"


def _ground_truth_files(sequence):
    """The ground truth beside the sequence's recording: files that exist, or that the
    simulator will write (recordings under simulate.out_dir); SUBVO's gt1.csv for a frame folder."""
    rec = Path(CLIPS[("eval", sequence)].path)
    folder = rec.parent
    sim = config.get("simulate") or {}
    sim_dir = Path(sim.get("out_dir", "resources/demo"))
    # the lossless render or its H.264 delivery (video.mp4), both beside the ground truth
    simulated = (
        rec.name in ("video.mkv", "video.mp4")
        and folder.parent == sim_dir
        and folder.name in (sim.get("recordings") or {})
    )
    out = {}
    for key, name in GT_FILES.items():
        if simulated or (folder / name).exists():
            out[key] = str(folder / name)
    if "poses" not in out and (folder / "gt1.csv").exists():
        out["poses"] = str(folder / "gt1.csv")
    return out


def metrics_inputs(wildcards):
    return {
        "video": metrics_video(wildcards.method, wildcards.sequence),
        "sidecar": f"results/clips/eval/{wildcards.sequence}.json",
        "snowy": f"results/clips/eval/{wildcards.sequence}.mkv",
        **_ground_truth_files(wildcards.sequence),
    }


def metrics_outputs(name="metrics.json"):
    """One file of every method x sequence measured (a ceiling only where the sequence has that twin)."""
    return [
        f"results/metrics/{m}/{s}/{name}"
        for m in METRICS_METHODS
        for s in METRICS_SEQUENCES
        if m not in CEILINGS or m in _ground_truth_files(s)
    ]


# ---------------------------------------------------------------- phases (phases.smk)


def _simulated_recordings():
    """The simulate.recordings that a configured recording reads (what `make report` renders)."""
    used = {Path(r["path"]).parent for r in config["recordings"].values()}
    return [name for name in SIM_RECORDINGS if Path(SIM_DIR) / name in used]
