# Stage: metrics — every enhancement method on every evaluation sequence, then one table.
#   results/metrics/{method}/{sequence}/{metrics.json,frames.csv,trajectory.txt,dense.ply}
#   results/metrics/summary.{csv,json}
import os
from pathlib import Path

METRICS = config["metrics"]
METRICS_METHODS = list((config.get("enhance") or {}).get("methods") or {"none": {}})
METRICS_SEQUENCES = list(config["eval_sequences"])
# Ground-truth files a recording folder may hold beside its video (the simulator writes them all).
GT_FILES = {"clean": "clean.mkv", "poses": "poses.txt", "intrinsics": "intrinsics.json", "depth": "depth.npz",
            "snow": "snow.npz"}
# 'clean': the clean twin measured like a method (the ceiling), on the sequences that have one.
METRICS_METHODS = METRICS_METHODS + ["clean"]


def metrics_video(method, sequence):
    """Method 'none' is the evaluation clip itself, 'clean' its clean twin; any other its enhanced video."""
    if method == "none":
        return f"results/clips/eval/{sequence}.mkv"
    if method == "clean":
        return _ground_truth_files(sequence)["clean"]
    return f"results/enhanced/{method}/{sequence}.mkv"


def _ground_truth_files(sequence):
    """The ground truth beside the sequence's recording: files that exist, or that the
    simulator will write (recordings under simulate.out_dir); SUBVO's gt1.csv for a frame folder."""
    rec = Path(CLIPS[("eval", sequence)].path)
    folder = rec.parent
    sim = config.get("simulate") or {}
    sim_dir = Path(sim.get("out_dir", "resources/demo"))
    simulated = (rec.name == "video.mkv" and folder.parent == sim_dir
                 and folder.name in (sim.get("recordings") or {}))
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
    return [f"results/metrics/{m}/{s}/{name}" for m in METRICS_METHODS for s in METRICS_SEQUENCES
            if m != "clean" or "clean" in _ground_truth_files(s)]


rule metrics:
    input:
        unpack(metrics_inputs),
    output:
        metrics="results/metrics/{method}/{sequence}/metrics.json",
        frames="results/metrics/{method}/{sequence}/frames.csv",
        trajectory="results/metrics/{method}/{sequence}/trajectory.txt",
        cloud="results/metrics/{method}/{sequence}/dense.ply",
    params:
        options=METRICS,
        seed=config["seed"],
        ground_truth=lambda wc: sorted(_ground_truth_files(wc.sequence)),
    log:
        "results/logs/metrics/{method}/{sequence}.log",
    benchmark:
        "results/benchmarks/metrics/{method}/{sequence}.tsv",
    threads: METRICS["threads"]
    wildcard_constraints:
        method="|".join(METRICS_METHODS),
        sequence="|".join(METRICS_SEQUENCES) or "NONE",
    resources:
        mem_mb=6000,
        runtime=30,
    script:
        "../scripts/metrics.py"


rule metrics_summary:
    input:
        metrics=metrics_outputs(),
    output:
        csv="results/metrics/summary.csv",
        json="results/metrics/summary.json",
    log:
        "results/logs/metrics/summary.log",
    benchmark:
        "results/benchmarks/metrics_summary.tsv",
    resources:
        mem_mb=1000,
        runtime=5,
    script:
        "../scripts/metrics_summary.py"


REPORT_SECTIONS["summary"] = ["results/metrics/summary.json"]
REPORT_SECTIONS["metrics"] = (["results/metrics/summary.json", "results/metrics/summary.csv"]
                              + metrics_outputs("frames.csv") + metrics_outputs("dense.ply"))
