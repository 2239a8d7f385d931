# History: a stage 2 of the 5-frame stage 1 (config/pretrain.yaml before 2026-12-25, when the
# tiny model moved to 3 frames): to rerun it, run that file with its train.model.frames set to 5 first.
# Stage 2 of the pre-training recipe (NOT SHIPPED), stop 24, 2026-12-15: fine-tune the candidate of
# config/pretrain.yaml (its output, results/pretrain/model.pt = the mean of run E's checkpoints
# 1000-3200) with a gate that pays more for false positives (loss.alpha_pos_weight 3, was 20) at
# the paper's learning rate (1e-4), 1000 steps, and keep the mean of its checkpoints 200-1000:
#   PYTHONPATH=src python -m marinesnow.train.pretrain --config config/pretrain.yaml --out results/pretrain
#   PYTHONPATH=src python -m marinesnow.train.pretrain --config config/pretrain-finetune.yaml --out results/pretrain-ft
# Measured (2 threads, 33 min; ran with init at a copy of results/pretrain/model.pt that equals it
# to 4.8e-7): validation PSNR 36.49, 36.59, 36.60, 36.61, 36.59 at steps 200..1000 (input 35.44),
# the average 36.61.
# - tests/metrics/test_ood.py's composited set: full strength +2.44 dB mean, +0.75 worst (issue 14's
#   +2 dB bar passes); a quarter of the snow +0.03 / +0.00. The recipe's own items +1.17 / -0.02,
#   light snow -0.00 / -0.18, colour shift <= 0.03.
# - But on frames with NO snow it still darkens bright details: the recipe's snow-free windows
#   0.066 % of a frame mean, 0.29 % worst (SUBVO: the pole's rim, the timestamp, grout; the
#   renders 0-0.15 %), the test's SUBVO windows 0.128 % / 0.322 %, against the bar of 0.01 %
#   (tests/metrics/test_ood.py::test_weights_leave_snow_free_frames_alone). Not shipped.
#   A transience guard at inference (keep the change only where the centre is brighter than every
#   flow-aligned neighbour by 8 levels) cuts that to 0.037 % / 0.099 % (the timestamp's changing
#   digits remain) and the gain to +0.62 dB: real snow drifts slowly, so the guard vetoes it too.
seed: 2024
pretrain:
  seed: 7
  sequences: 96
  length: 24
  train_sources:
  - name: survey_a
    store: results/store/clean/survey_a.npy
  - name: survey_b
    store: results/store/clean/survey_b.npy
  - name: subvo
    images: ../shared/data/subvo/images
    frames:
    - 0
    - 180
    size:
    - 640
    - 360
  masks:
  - results/masks/hover_a/masks.npy
  val_per_source: 3
  val_sources:
  - name: subvo_heldout
    images: ../shared/data/subvo/images
    frames:
    - 180
    - 220
    size:
    - 640
    - 360
  - name: subvo_blue
    images: ../shared/data/subvo/images
    frames:
    - 180
    - 220
    size:
    - 640
    - 360
    palette: blue_water
  - name: render_blue
    store: results/store/clean/survey_c.npy
    palette: blue_water
  - name: render_green
    store: results/store/clean/survey_c.npy
    palette: green_coastal
  - name: render_reef
    store: results/store/clean/survey_c.npy
    palette: warm_reef
  - name: render_shallow
    store: results/store/clean/survey_c.npy
    palette: bright_shallow
  average_from: 200
train:
  preset: tiny
  steps: 1000
  epochs: null
  batch_size: 4
  lr: 0.0001
  val_every: 200
  checkpoint_every: 200
  keep_checkpoints: 0
  threads: 1
  loss:
    kind: harmless
    alpha: 1.0
    alpha_pos_weight: 3
    alpha_threshold: 24
    restore: 1.0
    restore_on: both
  model:
    snow_cues: true
    darken_only: true
    alpha_floor: 0.5
  init: results/pretrain/model.pt
dataset:
  augment:
    crop: 96
    hflip: true
    vflip: true
    colour:
      enabled: true
    snow:
      gain:
      - 0.25
      - 3.0
      layers: 3
