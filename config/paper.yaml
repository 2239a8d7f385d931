# The paper-scale experiment (Malyugina et al., "Marine Snow Removal Using Internally Generated
# Pseudo Ground Truth"): 550x600 static snow patches, 300 training and 10 test sequences,
# at least 83,000 (snowy, clean) pairs, 512x512 training crops.
#
#   snakemake --profile profiles/slurm --configfile config/paper.yaml results/report.html   # a cluster
#   snakemake -j8 --configfile config/paper.yaml results/report.html                        # one GPU box
#
# The recordings below are placeholders for your own full-HD footage: point each `path` at a
# video file (or a folder of frames with its `fps`) and adjust the clip times. The numbers of
# the dataset (splits, lengths, patch size, crops) are the paper's and need no change.
# Every key is described in workflow/schemas/config.schema.yaml.

seed: 0

recordings:
  survey_1: {path: data/paper/survey_1.mp4}     # minimal-snow survey footage (2048x1080, 25 fps)
  survey_2: {path: data/paper/survey_2.mp4}
  survey_3: {path: data/paper/survey_3.mp4}
  hover_1: {path: data/paper/hover_1.mp4}       # static camera in heavy snow
  hover_2: {path: data/paper/hover_2.mp4}
  inspection_1: {path: data/paper/inspection_1.mp4}   # snowy inspection footage to evaluate on
  inspection_2: {path: data/paper/inspection_2.mp4}

# Ten clean clips of 20 s (500 frames at 25 fps): sequences of 280 frames start anywhere in them.
clean_clips:
  survey_1a: {recording: survey_1, start: "00:00:00.000", end: "00:00:20.000"}
  survey_1b: {recording: survey_1, start: "00:01:00.000", end: "00:01:20.000"}
  survey_1c: {recording: survey_1, start: "00:02:00.000", end: "00:02:20.000"}
  survey_1d: {recording: survey_1, start: "00:03:00.000", end: "00:03:20.000"}
  survey_2a: {recording: survey_2, start: "00:00:00.000", end: "00:00:20.000"}
  survey_2b: {recording: survey_2, start: "00:01:00.000", end: "00:01:20.000"}
  survey_2c: {recording: survey_2, start: "00:02:00.000", end: "00:02:20.000"}
  survey_2d: {recording: survey_2, start: "00:03:00.000", end: "00:03:20.000"}
  survey_3a: {recording: survey_3, start: "00:00:00.000", end: "00:00:20.000"}   # test only
  survey_3b: {recording: survey_3, start: "00:01:00.000", end: "00:01:20.000"}   # test only

# Snow: 12 s static clips (300 frames), two 550x600 patches each (boxes: x, y, w, h).
snow_clips:
  hover_1a: {recording: hover_1, start: 0, end: 12, patches: [[100, 200, 550, 600], [1300, 240, 550, 600]]}
  hover_1b: {recording: hover_1, start: 60, end: 72, patches: [[100, 200, 550, 600], [1300, 240, 550, 600]]}
  hover_1c: {recording: hover_1, start: 120, end: 132, patches: [[100, 200, 550, 600], [1300, 240, 550, 600]]}
  hover_2a: {recording: hover_2, start: 0, end: 12, patches: auto}
  hover_2b: {recording: hover_2, start: 60, end: 72, patches: auto}   # test only

# Evaluation: 1-2 minute cuts of snowy inspection footage (the paper's step 1).
eval_sequences:
  inspection_1a: {recording: inspection_1, start: "00:00:00.000", end: "00:01:30.000"}
  inspection_1b: {recording: inspection_1, start: "00:10:00.000", end: "00:11:30.000"}
  inspection_2a: {recording: inspection_2, start: "00:00:00.000", end: "00:02:00.000"}

masks:
  patch_size: [550, 600]     # [w, h] of the patches 'auto' searches for
  max_patches: 2
  mode: signed
  memory_mb: 4096
  snow_threshold: 12
  min_particle_area: 2
  analysis_frames: 600
  auto: {scale: 4, stride: 32, delta: 10, max_change: 2.0, max_drift: 3.0, max_moving: 0.02,
         max_dark: 0.01, min_snow: 0.0005}

dataset:
  frames: 5                  # snowy frames per training item, centred on the pair's frame
  mask_continuation: pingpong
  splits:
    train: {sequences: 300, length: 280}   # 84,000 training pairs
    test: {sequences: 10, length: 280}     # 2,800 test pairs
  holdout:
    clean: [survey_3a, survey_3b]
    masks: [hover_2b]
  augment: {crop: 512, hflip: true, vflip: false}
  test_crop: null            # test items: the whole 550x600 pair

# The paper's recipe: preset paper, L1 loss, Adam, lr 1e-4, 5-frame inputs, 512x512 crops
# (dataset.augment.crop); 20 epochs over the 84,000 training pairs. Set gpus > 1 for DDP
# under torchrun on one node; the SLURM profile asks for that many GPUs.
train:
  preset: paper
  epochs: 20
  steps: null
  batch_size: 1
  lr: 0.0001
  device: cuda
  gpus: 1
  amp: true
  val_every: 5000
  val_items: 200
  checkpoint_every: 2000
  threads: 16
  workers: 8
  mem_mb: 64000
  runtime: 2880

# Every evaluation sequence through every method (BEM, the paper's other enhancer, plugs in as
# an `external` command once installed; see config/config.yaml).
enhance:
  methods:
    none: {}
    median_spatial: {k: 5}
    median_temporal: {k: 3, frames: 5}
    bvimamba: {kind: model, checkpoint: results/train/model.pt, tile: 512, overlap: 64, batch: 4, device: cuda}
    # bem: {kind: external, command: "python /opt/BEM/infer.py --input {input} --output {output}"}
  preview: true
  stills: 3
  threads: 8

metrics:
  threads: 8
  features: {detector: sift, stride: 1}
  sfm: {stride: 5, max_images: 300, max_image_size: 1600, max_num_features: 8192}
  dense: {backend: auto, scale: 0.5}
