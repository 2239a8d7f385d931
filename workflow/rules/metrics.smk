# Stage: metrics — every enhancement method on every evaluation sequence, then one table.
#   results/metrics/{method}/{sequence}/{metrics.json,frames.csv,trajectory.txt,dense.ply}
#   results/metrics/summary.{csv,json}
import os
from pathlib import Path

METRICS = config["metrics"]
METRICS_METHODS = list((config.get("enhance") or {}).get("methods") or {"none": {}})
METRICS_SEQUENCES = list(config["eval_sequences"])
# Ground-truth files a recording folder may hold beside its video (the simulator writes them all).
GT_FILES = {
    "clean": "clean.mkv",
    "clean_delivered": "clean.mp4",
    "poses": "poses.txt",
    "intrinsics": "intrinsics.json",
    "depth": "depth.npz",
    "snow": "snow.npz",
}
# The clean twin measured like a method, on the sequences that have one: 'clean' as rendered
# (lossless: no snow and no codec) and 'clean_delivered' through the input's own delivery codec
# (the ceiling a snow remover can reach: it cannot undo the codec).
CEILINGS = ["clean", "clean_delivered"]
METRICS_METHODS = METRICS_METHODS + CEILINGS


rule metrics:
    input:
        unpack(metrics_inputs),
    output:
        metrics="results/metrics/{method}/{sequence}/metrics.json",
        frames="results/metrics/{method}/{sequence}/frames.csv",
        trajectory="results/metrics/{method}/{sequence}/trajectory.txt",
        cloud="results/metrics/{method}/{sequence}/dense.ply",
    log:
        "results/logs/metrics/{method}/{sequence}.log",
    benchmark:
        "results/benchmarks/metrics/{method}/{sequence}.tsv"
    wildcard_constraints:
        method="|".join(METRICS_METHODS),
        sequence="|".join(METRICS_SEQUENCES) or "NONE",
    priority: chain_priority
    conda:
        "../envs/marinesnow.yaml"
    threads: METRICS["threads"]
    resources:
        mem_mb=6000,
        runtime=30,
    params:
        options=METRICS,
        seed=config["seed"],
        ground_truth=lambda wc: sorted(_ground_truth_files(wc.sequence)),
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
        "results/benchmarks/metrics_summary.tsv"
    conda:
        "../envs/marinesnow.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    script:
        "../scripts/metrics_summary.py"


REPORT_SECTIONS["summary"] = ["results/metrics/summary.json"]
REPORT_SECTIONS["metrics"] = (
    ["results/metrics/summary.json", "results/metrics/summary.csv"]
    + metrics_outputs("frames.csv")
    + metrics_outputs("dense.ply")
)
