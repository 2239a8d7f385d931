# History: a stage 2 of the 5-frame stage 1 (config/pretrain.yaml before 2026-12-25, when the
# tiny model moved to 3 frames): to rerun it, run that file with its train.model.frames set to 5 first.
# Stage 2 of the pre-training recipe with hard negatives (stop 29, 2026-12-22): the last step of
# config/pretrain.yaml's run (results/pretrain/model_last.pt; that run's checkpoint average is
# near the identity) fine-tuned at the paper's lr 1e-4 for 1000 steps, as config/pretrain-finetune.yaml,
# plus hard negatives: a quarter of the items with no snow at all (dataset.augment.snow.free) and
# half with a burnt-in timecode/depth/heading overlay in input and target alike (snow.overlay,
# src/marinesnow/dataset/overlay.py); the model is the mean of its checkpoints 200-1000.
#   PYTHONPATH=src python -m marinesnow.train.pretrain --config config/pretrain.yaml --out results/pretrain
#   PYTHONPATH=src python -m marinesnow.train.pretrain --config config/pretrain-hardneg.yaml --out results/pretrain-hardneg --ship
# Shipped (stop 31, 2026-12-23) as resources/weights/tiny.pt, with the enhancer's mirrored border.
# Measured (stage 1 on 2 threads, 51 min of training; this stage on 1 thread beside another run,
# 17 min): validation PSNR 36.29, 36.41, 36.49, 36.57, 36.42 at steps 200..1000 (input 35.44),
# the checkpoint average 36.47.
# tests/metrics/test_ood.py's sets: full strength +2.17 dB mean, +0.67 worst, colour shift 0.07;
# a quarter of the snow +0.01 / +0.00; snow-free SUBVO windows 0.008 % of a frame mean, 0.021 %
# worst, and of that all but 4 pixels (0.0017 %) are on SUBVO's burnt-in timestamp (the seconds
# digits change every frame: bright, thin and transient). Stage 2 without hard negatives (G,
# config/pretrain-finetune.yaml) changed 0.32 % worst: the pole's rim, tile grout, the timestamp.
# Variants (same stage 1, same 1000 steps; full-strength gain / snow-free worst, on the scene):
#   free 0.25, overlay 0.3 (fonts 0.3-0.65), pos_weight 3: +2.16 dB / 0.025 %, 0 scene pixels
#   free 0.40, overlay 0.3, pos_weight 1: +1.62 dB / 0.011 %
#   free 0.35, overlay 0.3, pos_weight 2: +1.96 dB / 0.020 %
#   this file (free 0.25, overlay 0.5, fonts down to 0.22): +2.17 dB / 0.021 %, 4 scene pixels
# Both remaining marks (the timestamp in the top-left corner, a rim spot at the right edge) are
# frame-border effects: with the frames reflected by 16 px on every side at inference and cropped
# after, this model scores +2.14 dB mean, +0.64 worst, quarter +0.06 / +0.00, snow-free 0.0030 %
# worst, which passes every bar of tests/metrics/test_ood.py (not yet in the product's enhancer).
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
  preset: tiny
  steps: 1000
  threads: 1
  val_every: 200
