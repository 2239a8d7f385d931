# One target rule per phase of the pipeline, for dvc.yaml: each DVC stage runs
#   snakemake --allowed-rules <the phase's rules> phase_<name>
# so Snakemake builds that phase only, and the outputs of earlier phases (which DVC restores
# and checks) are plain inputs, whatever their mtimes or .snakemake metadata say.
# Included last: it names the files the stage files define.


#: phase -> its target files (dvc.yaml names the rules that build each: --allowed-rules).
PHASES = {
    "simulate": expand(f"{SIM_DIR}/{{sim}}/{{f}}", sim=_simulated_recordings(), f=SIM_FILES),
    "clips": clip_outputs() + [f"{c.stem}.json" for c in CLIPS.values()],
    "masks": mask_outputs("masks") + mask_outputs("info") + mask_outputs("median"),
    "dataset": (
        [DATASET_FILES[k] for k in ("summary", "manifest", "sequences")] + DATASET_FILES["stores"]
        if HAS_DATASET
        else []
    ),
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
DVC_METRICS = [
    "keypoints_per_frame",
    "matches_inlier_per_pair",
    "sfm_registered_fraction",
    "sfm_points",
    "dense_points",
    "dense_points_vs_none",
    "psnr",
    "ssim",
    "ate_rmse",
]
DVC_PLOTS = {"keypoints": "keypoints", "matches": "matches_inlier"}


rule dvc_views:
    input:
        summary="results/metrics/summary.json",
        frames=metrics_outputs("frames.csv"),
    output:
        metrics="results/dvc/metrics.json",
        plots=expand("results/dvc/plots/{plot}/{sequence}.csv", plot=DVC_PLOTS, sequence=METRICS_SEQUENCES),
    log:
        "results/logs/dvc_views.log",
    localrule: True
    conda:
        "../envs/marinesnow.yaml"
    params:
        figures=DVC_METRICS,
        columns=DVC_PLOTS,
        sequences=METRICS_SEQUENCES,
        methods=METRICS_METHODS,
    script:
        "../scripts/dvc_views.py"
