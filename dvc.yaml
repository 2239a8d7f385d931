# DVC versions what the pipeline makes (rendered footage, clips, masks, the dataset, the model,
# enhanced videos, metrics, the report); Snakemake still builds it. One stage per phase, each
# running Snakemake for that phase only (its phase_<name> target in workflow/rules/phases.smk):
#   --allowed-rules restricts the run to the phase's own rules, so the outputs of earlier
#   phases are plain inputs, never rebuilt by Snakemake whatever their mtimes (DVC checkouts
#   and pulls write them in any order) or whether .snakemake/ metadata exists (a fresh clone).
# DVC decides what is stale (deps, params from config/config.yaml, the code a phase runs: the
# stage's subpackage, the subpackages it imports and the shared modules; tests/test_package.py
# walks each script's imports and fails when one is not covered),
# deletes a stale stage's outs and runs it; Snakemake then rebuilds all of that phase.
# `snakemake` must be on PATH (. .venv/bin/activate). Run `dvc repro`, commit dvc.lock.
# The simulate stage renders the built-in demo footage; with your own recordings, delete it
# and list the recordings as deps of `clips` instead (see README, "Versioning with DVC").

stages:
  simulate:
    cmd: snakemake phase_simulate --allowed-rules simulate phase_simulate
    deps:
      - workflow/rules/simulate.smk
      - workflow/scripts/simulate.py
      - src/marinesnow/sim
      - src/marinesnow/clips
      - src/marinesnow/__init__.py
      - src/marinesnow/config.py
      - src/marinesnow/errors.py
      - src/marinesnow/logs.py
      - src/marinesnow/outputs.py
    params:
      - config/config.yaml:
          - simulate
    outs:
      - resources/demo
      - results/benchmarks/simulate

  clips:
    cmd: snakemake phase_clips --allowed-rules clips phase_clips
    deps:
      - resources/demo
      - workflow/rules/clips.smk
      - workflow/scripts/extract_clip.py
      - src/marinesnow/clips
      - src/marinesnow/__init__.py
      - src/marinesnow/config.py
      - src/marinesnow/errors.py
      - src/marinesnow/logs.py
      - src/marinesnow/outputs.py
    params:
      - config/config.yaml:
          - recordings
          - clean_clips
          - snow_clips
          - eval_sequences
          - clips
    outs:
      - results/clips
      - results/benchmarks/clips

  masks:
    cmd: snakemake phase_masks --allowed-rules masks phase_masks
    deps:
      - results/clips/snow
      - workflow/rules/masks.smk
      - workflow/scripts/masks.py
      - src/marinesnow/masks
      - src/marinesnow/clips
      - src/marinesnow/__init__.py
      - src/marinesnow/config.py
      - src/marinesnow/errors.py
      - src/marinesnow/logs.py
      - src/marinesnow/outputs.py
    params:
      - config/config.yaml:
          - masks
          - snow_clips
    outs:
      - results/masks
      - results/benchmarks/masks

  dataset:
    cmd: snakemake phase_dataset --allowed-rules frame_store manifest phase_dataset
    deps:
      - results/clips/clean
      - results/masks
      - workflow/rules/dataset.smk
      - workflow/scripts/manifest.py
      - workflow/scripts/store.py
      - src/marinesnow/dataset
      - src/marinesnow/clips
      - src/marinesnow/__init__.py
      - src/marinesnow/config.py
      - src/marinesnow/errors.py
      - src/marinesnow/logs.py
      - src/marinesnow/outputs.py
    params:
      - config/config.yaml:
          - dataset
          - seed
    outs:
      - results/dataset/manifest.parquet
      - results/dataset/sequences.parquet
      - results/dataset/summary.json
      - results/store
      - results/benchmarks/frame_store
      - results/benchmarks/manifest.tsv

  train:
    # results/train/checkpoints/ is no out on purpose: DVC leaves it alone, and the train rule
    # resumes from it only a run with the same train config and dataset (see train.smk).
    cmd: snakemake phase_train --allowed-rules train phase_train
    deps:
      - results/dataset/manifest.parquet
      - results/dataset/sequences.parquet
      - results/dataset/summary.json
      - results/store
      - results/masks
      - workflow/rules/train.smk
      - workflow/scripts/train.py
      - resources/weights        # train.init: shipped fine-tunes from them
      - src/marinesnow/train
      - src/marinesnow/models
      - src/marinesnow/dataset
      - src/marinesnow/clips
      - src/marinesnow/metrics/__init__.py
      - src/marinesnow/metrics/groundtruth.py
      - src/marinesnow/__init__.py
      - src/marinesnow/config.py
      - src/marinesnow/errors.py
      - src/marinesnow/logs.py
      - src/marinesnow/outputs.py
    params:
      - config/config.yaml:
          - train
          - dataset        # augment and test_crop (whole sections: a config may leave keys out)
          - seed
    outs:
      - results/train/model.pt
      - results/benchmarks/train.tsv
    metrics:
      - results/train/summary.json
    plots:
      - results/train/log.csv:
          x: step
          y: loss
          title: Training loss (L1)

  enhance:
    cmd: snakemake phase_enhance --allowed-rules enhance phase_enhance
    deps:
      - results/clips/eval
      - results/train/model.pt
      - workflow/rules/enhance.smk
      - workflow/scripts/enhance.py
      - src/marinesnow/enhance
      - src/marinesnow/models
      - src/marinesnow/clips
      - src/marinesnow/__init__.py
      - src/marinesnow/config.py
      - src/marinesnow/errors.py
      - src/marinesnow/logs.py
      - src/marinesnow/outputs.py
    params:
      - config/config.yaml:
          - enhance
    outs:
      - results/enhanced
      - results/benchmarks/enhance

  metrics:
    cmd: snakemake phase_metrics --allowed-rules metrics metrics_summary dvc_views phase_metrics
    deps:
      - resources/demo           # the ground truth beside the rendered recordings
      - results/clips/eval
      - results/enhanced
      - workflow/rules/metrics.smk
      - workflow/rules/phases.smk
      - workflow/scripts/metrics.py
      - workflow/scripts/metrics_summary.py
      - workflow/scripts/dvc_views.py
      - src/marinesnow/metrics
      - src/marinesnow/clips
      - src/marinesnow/__init__.py
      - src/marinesnow/config.py
      - src/marinesnow/errors.py
      - src/marinesnow/logs.py
      - src/marinesnow/outputs.py
    params:
      - config/config.yaml:
          - metrics
          - seed
    outs:
      - results/metrics
      - results/benchmarks/metrics
      - results/benchmarks/metrics_summary.tsv
      - results/dvc/plots
    metrics:
      - results/dvc/metrics.json

  report:
    cmd: snakemake phase_report --allowed-rules report phase_report
    deps:
      - results/clips
      - results/masks
      - results/dataset/manifest.parquet
      - results/dataset/sequences.parquet
      - results/dataset/summary.json
      - results/store
      - results/train/log.csv
      - results/train/summary.json
      - results/enhanced
      - results/metrics
      - results/benchmarks/simulate     # runtime per rule (provenance); each stage's own
      - results/benchmarks/clips
      - results/benchmarks/masks
      - results/benchmarks/frame_store
      - results/benchmarks/manifest.tsv
      - results/benchmarks/train.tsv
      - results/benchmarks/enhance
      - results/benchmarks/metrics
      - results/benchmarks/metrics_summary.tsv
      - workflow/rules/report.smk
      - workflow/scripts/report.py
      - resources/weights        # the weights section
      - src/marinesnow/report
      - src/marinesnow/clips
      - src/marinesnow/dataset/__init__.py
      - src/marinesnow/dataset/compose.py
      - src/marinesnow/enhance/__init__.py
      - src/marinesnow/enhance/tiling.py   # metrics.ood's model_enhancer mirrors the border as enhance does
      - src/marinesnow/metrics
      - src/marinesnow/train/__init__.py
      - src/marinesnow/train/log.py
      - src/marinesnow/__init__.py
      - src/marinesnow/config.py
      - src/marinesnow/errors.py
      - src/marinesnow/logs.py
      - src/marinesnow/outputs.py
    params:
      - config/config.yaml:    # the report shows the whole config (provenance)
    outs:
      - results/report.html

# `dvc plots show` (and `dvc plots diff` across commits): the training curve above, plus
plots:
  - Validation PSNR (dB), model vs snowy input:
      x: step
      y:
        results/train/log.csv: [val_psnr, input_psnr]
  # per evaluation sequence (one file each), one line per method, as in the report:
  - results/dvc/plots/keypoints:
      x: frame
      y: keypoints
      template: per_method
      title: Keypoints per frame
  - results/dvc/plots/matches:       # verified frame-to-frame matches
      x: frame
      y: matches_inlier
      template: per_method
      title: Inlier matches per frame
