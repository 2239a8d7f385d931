# The paper-scale experiment (Malyugina et al., "Marine Snow Removal Using Internally Generated
# Pseudo Ground Truth"): 550x600 static snow patches, 300 training and 10 test sequences,
# at least 83,000 (snowy, clean) pairs, 512x512 training crops.
#
#   snakemake -j8 --configfile config/paper.yaml results/report.html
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

eval_sequences: {}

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
