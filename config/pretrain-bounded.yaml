# History: a stage 2 of the 5-frame stage 1 (config/pretrain.yaml before 2026-12-25, when the
# tiny model moved to 3 frames): to rerun it, run that file with its train.model.frames set to 5 first.
# Stage 2 of the pre-training recipe, config/pretrain-hardneg.yaml (what shipped at stop 31) with
# every alignment DCN's offsets bounded to 10 px of its level (train.model.offset_bound,
# BasicVSR++'s bound): the shipped weights' full-resolution DCN had diverged (63 px mean |offset|
# on a real SUBVO frame, 20-30 px on a static scene; models/diagnostics.py), so the restoration
# of the snow read pixels tens of pixels away. train.init adds the bound to stage 1's unbounded
# weights (no weight changes shape).
#   PYTHONPATH=src python -m marinesnow.train.pretrain --config config/pretrain.yaml --out results/pretrain
#   PYTHONPATH=src python -m marinesnow.train.pretrain --config config/pretrain-bounded.yaml --out results/pretrain-bounded --ship
# Run 2026-12-24 (both stages on 2 threads: stage 1 56 min, this stage 16.4 min). NOT shipped:
# - Alignment sane throughout: mean |offset| on a real SUBVO frame x5 stayed at 0.6 px at full
#   resolution (0.1 / 0.4 / 0.8 px at 1/4, 1/2, cascade) in stage 1 (steps 200..3200) and in
#   every checkpoint of this stage, far under the bound. The shipped weights: 63.8 px.
#   Stage 1 did not diverge either (0.6 px at its last step), so the shipped weights' divergence
#   came with their own stage 2 from their own stage 1 (itself not reproduced here: this
#   stage 1's validation was 36.32 dB at step 3200, the shipped chain's 36.11).
# - Validation PSNR 36.18, 36.27, 36.61, ..., 36.62 at steps 200..1000 (input 35.44); the
#   checkpoint average 36.42 (shipped 36.47).
# - tests/metrics/test_ood.py's sets, average of steps 200-1000: full-strength snow +2.95 dB mean,
#   +1.18 worst, colour shift 0.11 (shipped +2.14 / +0.64 / 0.08); a quarter of the snow +0.23 /
#   +0.00; but snow-free windows 0.057 % of a frame changed worst (subvo_blue_water), over the
#   0.01 % bar (shipped 0.0043 %). Later averages gain more and harm more (600-1000: +3.21 dB,
#   0.109 %; step 1000 alone +3.31, 0.154 %); alpha_floor 0.6 / 0.7 at inference: 0.033 / 0.025 %.
#   The recipe's own 18 items: +0.98 dB mean, -0.78 dB worst on light snow (shipped -0.07).
# What next: the gain is real. More hard negatives (snow.free 0.4) and a 3x identity term were
# tried next (config/pretrain-bounded-id3.yaml): 0.041 %, still over; with alpha_floor 0.9 at
# inference that model passes every out-of-domain bar (its header has the figures).
dataset:
  augment:
    colour:
      enabled: true
    crop: 96
    hflip: true
    snow:
      gain:
      - 0.25
      - 3.0
      layers: 3
      free: 0.25
      overlay: 0.5
    vflip: true
pretrain:
  average_from: 200
  length: 24
  masks:
  - results/masks/hover_a/masks.npy
  seed: 7
  sequences: 96
  train_sources:
  - name: survey_a
    store: results/store/clean/survey_a.npy
  - name: survey_b
    store: results/store/clean/survey_b.npy
  - frames:
    - 0
    - 180
    images: ../shared/data/subvo/images
    name: subvo
    size:
    - 640
    - 360
  val_per_source: 3
  val_sources:
  - frames:
    - 180
    - 220
    images: ../shared/data/subvo/images
    name: subvo_heldout
    size:
    - 640
    - 360
  - frames:
    - 180
    - 220
    images: ../shared/data/subvo/images
    name: subvo_blue
    palette: blue_water
    size:
    - 640
    - 360
  - name: render_blue
    palette: blue_water
    store: results/store/clean/survey_c.npy
  - name: render_green
    palette: green_coastal
    store: results/store/clean/survey_c.npy
  - name: render_reef
    palette: warm_reef
    store: results/store/clean/survey_c.npy
  - name: render_shallow
    palette: bright_shallow
    store: results/store/clean/survey_c.npy
seed: 2024
train:
  batch_size: 4
  checkpoint_every: 200
  epochs: null
  init: results/pretrain/model_last.pt
  keep_checkpoints: 0
  loss:
    alpha: 1.0
    alpha_pos_weight: 3
    alpha_threshold: 24
    kind: harmless
    restore: 1.0
    restore_on: both
  lr: 0.0001
  model:
    alpha_floor: 0.5
    darken_only: true
    snow_cues: true
    offset_bound: 10.0
  preset: tiny
  steps: 1000
  threads: 2
  val_every: 200
