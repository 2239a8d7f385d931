# Pre-training recipe, stage 1 of what ships (resources/weights/<preset>.pt + .json): this file,
# then config/pretrain-bounded-id3.yaml from its last step, which writes them with --ship:
#   PYTHONPATH=src python -m marinesnow.train.pretrain --config config/pretrain.yaml --out results/pretrain
#   PYTHONPATH=src python -m marinesnow.train.pretrain --config config/pretrain-bounded-id3.yaml --out results/pretrain-bounded-id3 --ship
# Needs the demo's frame and mask stores (`make` builds them: results/store/clean/, results/masks/)
# and the SUBVO frames beside the repository (../shared/data/subvo, read in place, never copied).
#
# 2026-12-25: the tiny model ships with 3 input frames (train.model.frames; the preset and the
# paper keep 5). bench/bench_designs.py: the alignment registers every frame of the window to
# the centre one, so 3 frames enhance 1.76x and train 1.54x as fast as 5 on this CPU, and out of
# domain they did better, not worse (tests/metrics/test_ood.py's sets, floor 0.9, the shipped
# stage 2): +2.40 / +0.87 dB, shift 0.06 | quarter +0.20 | snow-free 0.0061 % against the
# 5-frame weights' +2.12 / +0.62, 0.02 | +0.02 | 0.0069 %. This file at 3 frames, 2 threads:
# 3200 steps in 2232 s (the 5-frame run: 3366 s), validation PSNR 35.62, 36.01, 36.19, 36.03,
# 35.05, 35.84, 35.83, 36.10 at steps 400..3200 (input 35.32; the checkpoint average 36.14),
# twice bit for bit (2026-12-24 and -25). The 5-frame figures below are the runs before.
# Stop 29 (2026-12-22) reran this file on 2 threads (51 min of training): validation PSNR 35.45, 35.44, 35.45,
# 35.45, 35.25, 35.66, 34.41, 36.11 at steps 400..3200 (not E's: the trajectory wanders with the
# thread count); its checkpoint average is near the identity (+0.06 dB on the recipe's items), so
# stage 2 with hard negatives (config/pretrain-hardneg.yaml) starts from its last step, model_last.pt.
# Stop 31 (2026-12-23) shipped that two-stage model (resources/weights/tiny.json records both
# stages' recipes; `--check` rebuilds stage 1 from the JSON when its file is not here).
# 2026-12-24 reran this file (validation 36.32 dB at step 3200) and shipped its stage 2
# config/pretrain-bounded-id3.yaml in place of pretrain-hardneg.yaml.
# This file is the best candidate so far (2026-12-15, stop 23), run E: out of domain it passes
# the do-no-harm test at both strengths (+1.00 dB), but fine-tuned by the demo (train.init) it
# broke SfM on eval_light (ATE 0.165 m vs 0.0013, dense points -8.5 %, reprojection error 0.86 px
# vs 0.30) while changing ~100 pixels a frame (flakes darkened; 81 dB from its input), where +1
# on a random 0.1 % of the pixels leaves SfM as it was; eval_heavy inliers 100.4 vs 101.7 none.
# Shipping it needs the tiny preset set to its model keys below. Run E: the tiny preset with the snow cues, a
# gate that only darkens (model.darken_only) and acts only over an alpha of 0.5 (alpha_floor),
# trained on heavier and denser snow than hover_a's (dataset.augment.snow: 1-3 mask layers,
# contrast over 8 levels times 0.25-3) for 3200 steps at lr 1e-3, batch 4, 96x96 crops; the
# shipped model is the mean of its checkpoints at steps 1000, 1200, ..., 3200 (average_from).
# Steps 0-1000 ran on 1 thread and 1000-3200 on 2 (resumed; ~60 min in all on 2 shared cores):
# `--check 800` rebuilds bit for bit, a full rebuild on 1 thread is float noise away from it.
# Why the average: the run wanders. Validation PSNR (input 35.44 dB) 35.45, 35.61, 35.47, 36.04,
# 34.71, 35.46, 35.85, 36.12 at steps 400..3200, and out of domain (tests/metrics/test_ood.py's
# set at full / quarter strength, worst item) step 1400 +0.13 / -4.52 dB, 1600 +0.00 / +0.00,
# 1800 -2.48 / -11.17, 2000 -1.04 / -6.38. The average from 1000 on: the recipe's 18 items
# +0.77 dB mean, -0.03 worst, colour shift 0.02; the same windows with a quarter of the snow
# -0.07 mean, -0.86 worst (0.1 grey level RMS over 1.04 at 47.8 dB; subvo_blue 1); the test's
# set +1.00 mean, +0.45 worst, shift 0.12, and at a quarter +0.03 / +0.00 / 0.01. Later starts
# gain more on heavy snow and harm light snow (from 1400: +1.98 / -0.55 on the test's set; from
# 2400: +2.24 / -2.82), and the recipe's own validation picks the start (from 1000: -0.03 and
# -0.86 worst; 1400: -0.26 and -3.10; 2000: -2.22 and -9.82). Short of issue 14's +2 dB mean.
# With darken_only alone, stop 22's run D (below) scores exactly as without it: its harm is
# darkening, where its alpha opens on bright textures (tile grout, 10 % of real SUBVO pixels
# over 0.5 at step 1600 of this run). Bounding the darkening by the cues at inference (out >=
# opening, or >= the neighbours' dilation) keeps -2.2 dB (spatial) or kills the gain (temporal).
# Stage 2, config/pretrain-finetune.yaml (stop 24): this candidate fine-tuned at lr 1e-4 with
# alpha_pos_weight 3 gains +2.44 dB on the test set with no composited harm, and still fails the
# snow-free check (0.32 % of a frame). What next: a lower learning rate (the paper's 1e-4) or an EMA of the weights over a longer
# run (a GPU), and a gate that sees more than 9x9 of context (its false positives are textures).
# Stop 24 (2026-12-15) measured the candidate twice more:
# - On frames with NO snow (the held-out SUBVO frames 180-220 in 5 palettes, whole 640x360
#   windows) it changes 0.04-0.49 % of the pixels by more than 10 grey levels (mean 0.17 %, up
#   to 139 levels): it darkens the bright rim of the pole, the burnt-in timestamp and spots of
#   tile grout. That is harm, and the composited test set cannot see it (PSNR and mean colour
#   barely move). Raising its alpha floor at inference does not cure it: floor 0.7 -> +0.76 dB,
#   0.11 % changed; 0.85 -> +0.51 dB, 0.07 % (max 0.28 %). The JSON now records this check
#   (snow_free) and tests/metrics/test_ood.py holds shipped weights to <= 0.01 % of a frame.
# - The eval_light SfM break is a bistable reconstruction, not noise: the same frames under 8
#   mapper seeds broke 2 times (seeds 0 and 4, the same bent trajectory, 0.86 px), no
#   enhancement 0 times; COLMAP's default bundle adjustment budget does not fix it.
#
# History of the runs before (2026-12-14/15):
# The weights shipped before these were 300 steps, batch 2, 96x96 crops, on 2 shared CPU
# cores (31.8 min). That is far too short: the gated head stayed closed (alpha ~ sigmoid(-4)), so
# the shipped weights return their input (no harm, no gain; resources/weights/tiny.json). The
# setting that should meet issue 14's bars (not yet verified): steps 20000, batch_size 8, crop 256,
# loss {kind: harmless, alpha: 1.0, alpha_pos_weight: 10} so the alpha learns where snow is
# before it learns "never snow", and more scenes (the simulator's scene randomisation): about an
# hour on one GPU.
#
# Tried on 2026-12-15 (2 shared CPU cores, from scratch): steps 1600, batch 4, crop 96,
# loss {kind: harmless, alpha: 1.0, alpha_pos_weight: 10}, val_every 400. Validation PSNR (input
# 35.44 dB): step 400 34.95 (the alpha had learned only the prior, 0.39 on and off the snow, and
# shifted colours by 2 grey levels), 800 35.19, 1200 35.44 = the input (the gate had closed
# again). Through the gate alone the restoration learns only where the gate is open, so the
# gate in front of an untrained restoration closes: train.loss.restore (L1 of the restoration
# before the gate on the snow) supervises it directly.
# Then with restore: 1.0 (this file with steps 2400, batch_size 4, val_every 400,
# checkpoint_every 200, loss {kind: harmless, alpha: 1.0, alpha_pos_weight: 10, restore: 1.0};
# 72 min on one core beside other jobs; bit for bit: step 400 and 1600 matched a second run exactly):
# validation PSNR 35.26, 35.46, 35.78, 35.99, 36.54, 37.25 dB at steps 400..2400, still rising;
# out of domain a mean gain of +1.81 dB but 6 of 18 items worse (to -0.99 dB, two of the three
# real SUBVO frames) with a 1-grey-level colour shift everywhere. Not shipped: the alpha never
# left its weighted prior (0.36-0.43 off the snow, 0.38-0.52 on it; the dilated snow region is
# 8 % of a training crop, median 4.8 %, where with pos_weight 10 an alpha that knows nothing
# settles at 10f/(9f+1) = 0.34-0.47), so the output is a global 40 % blend of the
# restoration, whose own colour is off by 1.7-3.8 grey levels. The next step is the gate's
# input, not more steps: give alpha_head the temporal residual (centre minus the per-pixel
# min/median of the window, the statistic the masks come from; it separates snow at AUC
# 0.98-0.999 on the renders), then rerun this.
# That 2400-step model on the out-of-domain test's own set (tests/metrics/test_ood.py: held-out
# SUBVO in five waters under resources/weights/ood_snow.npz, heavier snow than hover_a's) gains
# +2.80 dB mean, +0.70 dB worst, colour shift 1.21: it passed that test as it was. With the same
# snow at a quarter strength it is -1.50 dB on one item (mean +0.58), so the test now also
# checks light snow. Light snow is what the recipe validates on: bench/bench_ood_ceiling.py says
# a perfect remover of every pixel over 10 levels gains only +2.81 dB mean there (+1.96 over 30
# levels), with 58 % of the input's error in pixels at most 10 levels off, the masks' haze.
# Tried on 2026-12-15 (stop 22), all from scratch, 1 thread each, batch 4, crop 96:
#   model {snow_cues: true} (models/cues: the centre's white top-hat and its brightness over the
#   neighbours, fed to the alpha), loss {alpha: 1, alpha_pos_weight: 10, restore: 1} with
#   restore_on snow / all, 400 steps: the alpha still at its prior (the region over 10 levels is
#   the haze, which no cue finds: the top-hat's AUC against it 0.48-0.70); validation 35.53 / 35.13 dB.
#   + alpha_threshold 24 (the alpha learns the flakes), restore_on all: at 400 steps the
#   restoration is the identity (its error on the flakes 39.8 levels, the input's 39.7).
#   + restore_on both, alpha_pos_weight 20 (the recipe below with steps 1600, val_every 400,
#   checkpoint_every 200, model {snow_cues: true}, loss {kind: harmless, alpha: 1,
#   alpha_pos_weight: 20, alpha_threshold: 24, restore: 1, restore_on: both}): the alpha ranks
#   the flakes better (AUC over 24 levels 0.84 at step 400 vs 0.77 for the 2400-step model), and
#   validation 35.44, 35.66, 36.12, 36.04 dB at 400..1600 (the old run: 35.26, 35.46, 35.78,
#   35.99); 53 min. At step 1600 it is the safest model yet, not yet harmless: the recipe's 18
#   items +0.59 dB mean, -0.12 worst, colour shift 0.08; the test's set +1.12 mean, +0.06 worst,
#   shift 0.28; at a quarter strength +0.18 mean, -0.25 worst (the test allows -0.05), shift 0.06.
#   Not shipped (the 2400-step model's were -1.50 worst and shifts of ~1).
#   Resumed to step 2400 (validation 36.43, 36.53 dB at 2000, 2400): more gain and more harm -
#   recipe items +1.09 mean, -1.14 worst (real SUBVO), shift 0.18; test set +2.73 / +0.94 /
#   1.09; quarter strength +1.40 mean, -2.63 worst, shift 0.29. Steps alone do not make it safe.
#   Gating the alpha further by the cues alone (no change where the top-hat is under 6-12
#   levels) does not remove the harm on light snow (-1.48 instead of -1.50 dB for the 2400-step
#   model): the harm is on the flakes and textures the cues do flag, where the restoration is
#   worse than a faint flake (its colour is off by 2-4 levels). What should come next: more
#   and heavier snow in training (hover_a has 0.3 % of pixels over 30 levels, ood_snow 3.5 %; a
#   random gain on M_t), more steps (a GPU), and a restoration whose colour cannot drift (e.g. a
#   predicted snow layer subtracted, clamped to darken only).
# Check what ships: `python -m marinesnow.train.pretrain --check --out results/pretrain-check`.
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
  average_from: 1000
train:
  preset: tiny
  steps: 3200
  epochs: null
  batch_size: 4
  lr: 0.001
  val_every: 400
  checkpoint_every: 200
  keep_checkpoints: 0
  threads: 2
  loss:
    kind: harmless
    alpha: 1.0
    alpha_pos_weight: 20
    alpha_threshold: 24
    restore: 1.0
    restore_on: both
  model:
    frames: 3
    snow_cues: true
    darken_only: true
    alpha_floor: 0.5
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
