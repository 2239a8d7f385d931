# Pre-training recipe of the shipped weights (resources/weights/<preset>.pt + .json):
#   PYTHONPATH=src python -m marinesnow.train.pretrain --config config/pretrain.yaml --out results/pretrain --ship
# Needs the demo's frame and mask stores (`make` builds them: results/store/clean/, results/masks/)
# and the SUBVO frames beside the repository (../shared/data/subvo, read in place, never copied).
#
# What ships was trained with exactly this file: 300 steps, batch 2, 96x96 crops, on 2 shared CPU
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
# Check what ships: `python -m marinesnow.train.pretrain --check --out results/pretrain-check`.
seed: 2024
pretrain:
  seed: 7
  sequences: 96            # planned over all train sources, as the dataset stage plans
  length: 24
  train_sources:
    - {name: survey_a, store: results/store/clean/survey_a.npy}
    - {name: survey_b, store: results/store/clean/survey_b.npy}
    - {name: subvo, images: ../shared/data/subvo/images, frames: [0, 180], size: [640, 360]}
  masks: [results/masks/hover_a/masks.npy]
  # out of domain: never trained on (held-out SUBVO frames; the held-out render in other waters)
  val_per_source: 3
  val_sources:
    - {name: subvo_heldout, images: ../shared/data/subvo/images, frames: [180, 220], size: [640, 360]}
    - {name: subvo_blue, images: ../shared/data/subvo/images, frames: [180, 220], size: [640, 360], palette: blue_water}
    - {name: render_blue, store: results/store/clean/survey_c.npy, palette: blue_water}
    - {name: render_green, store: results/store/clean/survey_c.npy, palette: green_coastal}
    - {name: render_reef, store: results/store/clean/survey_c.npy, palette: warm_reef}
    - {name: render_shallow, store: results/store/clean/survey_c.npy, palette: bright_shallow}
train:
  preset: tiny
  steps: 300
  epochs: null
  batch_size: 2
  lr: 0.001
  val_every: 0
  checkpoint_every: 25
  keep_checkpoints: 1
  threads: 1
  loss: {kind: harmless}
dataset:
  augment:
    crop: 96
    hflip: true
    vflip: true
    colour: {enabled: true}
