# One target rule per phase of the pipeline, for dvc.yaml: each DVC stage runs
#   snakemake --allowed-rules <the phase's rules> phase_<name>
# so Snakemake builds that phase only, and the outputs of earlier phases (which DVC restores
# and checks) are plain inputs, whatever their mtimes or .snakemake metadata say.
# Included last: it names the files the stage files define.
from pathlib import Path


def _simulated_recordings():
    """The simulate.recordings that a configured recording reads (what `make report` renders)."""
    used = {Path(r["path"]).parent for r in config["recordings"].values()}
    return [name for name in SIM_RECORDINGS if Path(SIM_DIR) / name in used]


#: phase -> its target files (dvc.yaml names the rules that build each: --allowed-rules).
PHASES = {
    "simulate": expand(f"{SIM_DIR}/{{sim}}/{{f}}", sim=_simulated_recordings(), f=SIM_FILES),
    "clips": clip_outputs() + [f"{c.stem}.json" for c in CLIPS.values()],
    "masks": mask_outputs("masks") + mask_outputs("info") + mask_outputs("median"),
    "dataset": ([DATASET_FILES[k] for k in ("summary", "manifest", "sequences")] + DATASET_FILES["stores"]
                if HAS_DATASET else []),
    "train": ["results/train/model.pt"] if HAS_DATASET else [],
    "enhance": enhanced_videos(),
    "metrics": ["results/metrics/summary.json", "results/dvc/metrics.json"],
    "report": ["results/report.html"],
}


for _phase, _targets in PHASES.items():

    rule:
        name:
            f"phase_{_phase}"
        input:
            _targets,
        localrule: True


# The metrics in the shapes DVC reads (part of the metrics phase, not of `all`):
#   results/dvc/metrics.json   {sequence/method: headline figures}: `dvc metrics show|diff`
#   results/dvc/plots/{keypoints,matches}/{sequence}.csv: frame, method, value, for
#   `dvc plots show|diff` (template .dvc/plots/per_method.json: one line per method).
DVC_METRICS = ["keypoints_per_frame", "matches_inlier_per_pair", "sfm_registered_fraction", "sfm_points",
               "dense_points", "dense_points_vs_none", "psnr", "ssim", "ate_rmse"]
DVC_PLOTS = {"keypoints": "keypoints", "matches": "matches_inlier"}


rule dvc_views:
    input:
        summary="results/metrics/summary.json",
        frames=metrics_outputs("frames.csv"),
    output:
        metrics="results/dvc/metrics.json",
        plots=expand("results/dvc/plots/{plot}/{sequence}.csv", plot=DVC_PLOTS, sequence=METRICS_SEQUENCES),
    params:
        figures=DVC_METRICS,
        columns=DVC_PLOTS,
    log:
        "results/logs/dvc_views.log",
    localrule: True
    run:
        import csv
        import json

        rows = json.loads(Path(input.summary).read_text())["rows"]
        figures = {f"{r['sequence']}/{r['method']}": {k: r[k] for k in params.figures if r.get(k) is not None}
                   for r in rows}
        Path(output.metrics).write_text(json.dumps(figures, indent=1, sort_keys=True) + "\n")
        for plot, column in params.columns.items():
            for sequence in METRICS_SEQUENCES:
                with open(f"results/dvc/plots/{plot}/{sequence}.csv", "w", newline="") as out:
                    w = csv.writer(out)
                    w.writerow(["frame", "method", column])
                    for method in METRICS_METHODS:
                        if not Path(f"results/metrics/{method}/{sequence}/frames.csv").exists():
                            continue  # 'clean' where the sequence has no clean twin
                        with open(f"results/metrics/{method}/{sequence}/frames.csv", newline="") as f:
                            w.writerows([r["frame"], method, r[column]] for r in csv.DictReader(f) if r[column])
        Path(log[0]).write_text(f"{len(figures)} rows of figures, {len(params.columns) * len(METRICS_SEQUENCES)} plot tables\n")
