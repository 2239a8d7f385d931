# config/pretrain-bounded.yaml with twice its hard negatives and three times the identity term:
# dataset.augment.snow.free 0.4 (0.25 there) and train.loss.identity 3.0 (1.0), from the same
# stage 1 (results/pretrain/model_last.pt), shipped (2026-12-24) as resources/weights/tiny.pt with
# its gate floor raised to 0.9 after training (pretrain.alpha_floor):
#   PYTHONPATH=src python -m marinesnow.train.pretrain --config config/pretrain.yaml --out results/pretrain
#   PYTHONPATH=src python -m marinesnow.train.pretrain --config config/pretrain-bounded-id3.yaml --out results/pretrain-bounded-id3 --ship
# Since 2026-12-24 both stages read 3 frames (train.model.frames; config/pretrain.yaml says why):
# this file at 3 frames, 1000 steps in 703 s on 2 threads, checkpoint-average validation PSNR
# 36.26 dB (input 35.32; the last step 36.57), the recipe's own out-of-domain items +0.95 dB mean,
# 0.00 worst (5 frames: +0.60, 0.00), snow-free worst 0.06 % (0.05 %); tests/metrics/test_ood.py's
# sets at floor 0.9: +2.40 / +0.87 dB, shift 0.06 | quarter +0.20 | snow-free 0.0061 %, where the
# 5-frame weights (the figures below) had +2.12 / +0.62, 0.02 | +0.02 | 0.0069 %.
# The demo at 3 frames (fresh make report, 2026-12-25), eval_heavy against none: inliers/pair
#   100.8 (103.0), scene inliers 87.3 (87.7), keypoints/frame 480 (486), dense points 343,482
#   (342,042), PSNR 27.45 (27.01), snow light removed 7.3 % (5 frames 2.3 %), changed off the snow
#   0.091 % (5 frames 0.058 %; bar 0.1 %); eval_light's matches and dense points within 0.3 % of none.
# 1000 steps, ~17 min on 2 threads; validation PSNR of the checkpoint average 36.56 dB (shipped 36.47).
# Alignment stays sane: mean |offset| on a real SUBVO frame x5 is 0.6 px at full resolution
# (0.1 / 0.4 / 0.8 px at 1/4, 1/2, cascade) in the average and at step 1000.
# tests/metrics/test_ood.py's sets (full-strength snow: mean / worst gain, colour shift; a quarter
# of the snow: mean gain; snow-free windows: worst share of a frame changed, bar 0.01 %):
#   this file, average of steps 200-1000          +2.69 / +1.06 dB, 0.10 | +0.17 | 0.041 %  x
#   the same, average of 600-1000                 +3.02 / +1.25 dB, 0.14 | +0.24 | 0.104 %  x
#   free 0.4 alone (identity 1), average 200-1000 +2.79 / +1.10 dB, 0.11 | +0.19 | 0.048 %  x
#   config/pretrain-bounded.yaml (free 0.25)      +2.95 / +1.18 dB, 0.11 | +0.23 | 0.057 %  x
#   this file's average with model.alpha_floor raised at inference (no retraining):
#     floor 0.80                                  +2.36 / +0.77 dB, 0.04 | +0.06 | 0.014 %  x
#     floor 0.85                                  +2.26 / +0.69 dB, 0.03 | +0.04 | 0.0104 % x
#     floor 0.90                                  +2.12 / +0.62 dB, 0.02 | +0.02 | 0.0069 % passes every bar
#   the shipped weights (resources/weights/tiny.pt, floor 0.5, 63.8 px diverged alignment):
#                                                 +2.14 / +0.64 dB, 0.08 | +0.06 | 0.0043 %
# Reading: more hard negatives and a stronger identity term move the snow-free harm little
# (0.057 -> 0.041 %) and cost gain; the floor moves both along one curve, and at 0.9 this model
# passes the out-of-domain bars at about the shipped weights' figures, with sane alignment.
# So it ships at floor 0.9 (pretrain.alpha_floor: trained at 0.5, since training at 0.9 would
# starve the gate's gradient below it); the demo's train.model matches (offset_bound 10,
# alpha_floor 0.9). Demo (fresh make report, fine-tuned by its train), eval_heavy, against the
# weights before (config/pretrain-hardneg.yaml, diverged alignment) and no enhancement:
#   inliers/pair 101.8 (before 98.8, none 103.0); scene inliers 87.6 (87.7 none); keypoints/frame
#   479 (451, none 486); dense points 342,251 (342,943; none 341,702); PSNR 27.12 (27.67, none
#   27.01); changed off the snow 0.058 % (0.245 %; bar 0.1 %). eval_light: every SLAM figure
#   within 0.1 % of none. It removes less of the demo's snow than the weights before and harms less.
# A veto on the temporal cue (change only where the centre is brighter than every neighbour's
# 5x5 or 9x9 dilation by 8 / 4 levels) kept snow-free frames at 0.0004 % but left +0.02-0.05 dB of
# the +2.95: the out-of-domain snow (real hover masks) mostly stays put between frames.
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
      free: 0.4
      overlay: 0.5
    vflip: true
pretrain:
  alpha_floor: 0.9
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
    identity: 3.0
  lr: 0.0001
  model:
    alpha_floor: 0.5
    darken_only: true
    frames: 3
    snow_cues: true
    offset_bound: 10.0
  preset: tiny
  steps: 1000
  threads: 2
  val_every: 200
