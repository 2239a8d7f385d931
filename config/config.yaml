# The embedded default: rendered underwater footage (resources/demo/, made by the `simulate`
# rule on first run), small enough for a laptop. To use your own footage, add it under
# `recordings:` and name clips of it below; see README.md ("Your own footage").
# Every key is described in workflow/schemas/config.schema.yaml.

seed: 0

# ---------------------------------------------------------------- synthetic demo footage
# Rendered by the `simulate` rule (marinesnow.sim) into {out_dir}/{name}/: video.mkv (snowy),
# clean.mkv (its clean twin), video.mp4 / clean.mp4 (both as an ROV delivers them: H.264),
# poses.txt (TUM), intrinsics.json, depth.npz, snow.npz, meta.json.
# Every key of a recording is optional (defaults: marinesnow.sim.presets.DEFAULTS; all keys in
# workflow/schemas/config.schema.yaml). One scene (scene.seed) is shared by all of them; start_x_m
# picks the stretch of pipeline a recording sees.
simulate:
  out_dir: resources/demo
  recordings:
    survey_lowsnow:          # clean reference footage (three scenes, three waters): a survey along
      path: survey           #   the pipeline, little snow; coastal green water over sand
      duration_s: 15         # exactly what clean_clips survey_a cuts (0-15 s): no unused frames
      start_x_m: 0
      path_seed: 1
      depth_every: 50
      snow: {density_per_m3: 40, seed: 11}
    survey_oceanic:          # ... clear blue oceanic water over rock, another scene (survey_b)
      path: survey
      duration_s: 15
      start_x_m: 0
      path_seed: 4
      depth_every: 50
      scene: {seed: 1, seabed: rock}
      water: {type: oceanic}
      snow: {density_per_m3: 40, seed: 16, gusts: {seed: 1}}
    survey_turbid:           # ... brown turbid water over mud, a third scene (survey_c)
      path: survey
      duration_s: 15
      start_x_m: 0
      path_seed: 5
      depth_every: 50
      scene: {seed: 2, seabed: mud}
      water: {type: turbid}
      snow: {density_per_m3: 40, seed: 17, gusts: {seed: 2}}
    hover_heavysnow:         # the snow-mask source: static camera, heavy snow drifting in a current
      path: hover
      duration_s: 20         # exactly what snow_clips hover_a cuts (0-20 s)
      start_x_m: 21
      depth_every: 0
      camera: {altitude_m: 1.5, heading_deg: 25, pitch_deg: 40}
      snow: {density_per_m3: 1000, seed: 12, current_mps: [0.05, 0.02, 0.0], gusts: {log_std: 0.5}}
    eval_heavy:              # evaluation: another stretch of the pipeline, heavy snow ...
      path: survey
      duration_s: 10
      start_x_m: 34
      path_seed: 3
      depth_every: 10
      snow: {density_per_m3: 3000, seed: 13}   # heavy enough to hurt SLAM: the clean twin has +29 % dense points, +33 % inliers (same 80 frames)
    eval_light:              # ... and the same stretch (same clean twin) with light snow
      path: survey
      duration_s: 10
      start_x_m: 34
      path_seed: 3
      depth_every: 10
      snow: {density_per_m3: 100, seed: 14}
    paper_survey:            # full size (2048x1080 @ 25 fps), on request only:
      preset: paper          #   marinesnow simulate --only paper_survey
      optional: true
      path: survey
      duration_s: 10
      start_x_m: 34
      path_seed: 3
      depth_every: 25
      snow: {density_per_m3: 600, seed: 15}

# ---------------------------------------------------------------- recordings
# id -> a video file (MP4/MOV/MKV...) or a folder of frames (sorted by name) with its fps.
# The demo reads what an ROV delivers: H.264 in MP4 (video.mp4; video.mkv is its lossless twin).
recordings:
  survey_lowsnow: {path: resources/demo/survey_lowsnow/video.mp4}
  survey_oceanic: {path: resources/demo/survey_oceanic/video.mp4}
  survey_turbid: {path: resources/demo/survey_turbid/video.mp4}
  hover_heavysnow: {path: resources/demo/hover_heavysnow/video.mp4}
  eval_heavy: {path: resources/demo/eval_heavy/video.mp4}
  eval_light: {path: resources/demo/eval_light/video.mp4}
  # pool: {path: ../shared/data/subvo/images, fps: 1}

# ---------------------------------------------------------------- clips
# Times are HH:MM:SS.mmm or seconds; a clip holds the frames with start <= t < end.
clean_clips:       # minimal-snow reference footage: the pseudo ground truth
  survey_a: {recording: survey_lowsnow, start: "00:00:00.000", end: "00:00:15.000"}
  survey_b: {recording: survey_oceanic, start: "00:00:00.000", end: "00:00:15.000"}
  survey_c: {recording: survey_turbid, start: "00:00:00.000", end: "00:00:15.000"}

snow_clips:        # snowy footage with a static background: the source of the snow masks
  hover_a: {recording: hover_heavysnow, start: 0, end: 20, patches: auto}

eval_sequences:    # enhanced and measured (8 s: the tiny model runs at ~0.6 frames/s on 1 CPU core)
  eval_heavy: {recording: eval_heavy, start: 0, end: 8}
  eval_light: {recording: eval_light, start: 0, end: 8}

# ---------------------------------------------------------------- snow masks
masks:
  patch_size: [183, 200]   # [w, h]: the paper's 550x600 at 2048x1080, scaled 1/3 for the 640x360 demo
  max_patches: 3
  mode: signed             # M_t = I_t - I_med (the paper); 'positive' clamps negative residuals
  memory_mb: 512
  snow_threshold: 12
  min_particle_area: 1
  auto: {scale: 4, stride: 8, delta: 10, max_change: 2.0, max_drift: 3.0, max_moving: 0.02,
         max_dark: 0.01, min_snow: 0.0005}

# ---------------------------------------------------------------- paired dataset
dataset:
  frames: 5
  mask_continuation: pingpong
  splits:
    train: {sequences: 24, length: 40}
    test: {sequences: 2, length: 40}
  holdout: {clean: [survey_c], masks: []}
  # hard negatives, like the shipped weights' second stage (config/pretrain-bounded-id3.yaml, 0.4
  # free there): a quarter of the items with no snow, half with a burnt-in overlay, so the
  # fine-tune keeps leaving snow-free pixels and on-screen text alone; and half of the items
  # through H.264 at CRF 18-28 (the evaluation is delivered at 23), so the fine-tune sees snow as
  # a delivery smears it. Against no codec, the same 200 steps, eval_heavy (none: 101.7 inliers/
  # pair, 341,665 dense points): train seed 0 (the demo's) 101.0 vs 100.6 inliers, 341,287 vs
  # 340,357 dense points; seed 1 101.7 vs 102.2, 341,904 vs 339,735; pixels changed off the snow
  # 0.057 vs 0.055 % and 0.014 vs 0.013 %. A share of 1.0 (seed 0): 101.1 inliers, 340,300
  augment: {crop: 128, hflip: true, vflip: false, snow: {free: 0.25, overlay: 0.5},
            codec: {share: 0.5, crf: [18, 28], dilate: 4}}
  test_crop: null

# ---------------------------------------------------------------- training (BVI-Mamba)
# The demo trains the small 'tiny' preset on the CPU in a few minutes; the paper's recipe is the
# schema's default (preset paper, lr 1e-4, batch 1, 20 epochs; patches from dataset.augment.crop).
train:
  preset: tiny
  init: shipped              # fine-tune the shipped pre-trained weights (resources/weights/tiny.pt)
  steps: 200
  epochs: null
  batch_size: 2
  lr: 0.0001                 # a fine-tune: the shipped weights' own stage-2 rate
  # the shipped weights' model (init: shipped needs the same): 3 input frames (the paper's 5 cost
  # 1.8x the time on a CPU and generalised no better: config/pretrain.yaml), fixed snow cues for
  # the alpha, a gate that may only darken (snow is added light), alignment offsets bounded to
  # 10 px (config/pretrain-bounded-id3.yaml); and, as those weights were made, a gate trained at
  # an alpha floor of 0.5 and shipped at 0.9 (acting only where its alpha is over 0.9). Against
  # training at 0.9, side by side on one render (eval_heavy, none 101.7 inliers/pair): inliers
  # 100.6 vs 99.1, scene inliers 86.5 vs 85.8 (none 86.5), pixels changed off the snow 0.055 %
  # vs 0.092 % (eval_light 0.050 vs 0.070 %), at the cost of less snow removed (5.4 vs 7.4 %)
  model: {frames: 3, snow_cues: true, darken_only: true, alpha_floor: 0.5, offset_bound: 10.0}
  ship_floor: 0.9
  loss: {kind: harmless, alpha_pos_weight: 3}   # L1 plus identity off the snow (train.loss)
  val_every: 100
  val_items: 16              # intermediate validations on 16 test pairs; the last one on all
  checkpoint_every: 100
  # one core: a second thread made the 200 steps only 1.4x faster (159 -> 113 s) and kept the
  # other core from a metrics job, so the whole demo runs sooner with the train job on one
  threads: 1

clips:
  preview: true    # an H.264 .mp4 beside every lossless FFV1 clip

# ---------------------------------------------------------------- enhancement
# Every evaluation sequence is enhanced with every method -> results/enhanced/{method}/{sequence}.mkv
enhance:
  methods:
    none: {}                                   # the input itself: the baseline
    median_spatial: {k: 5}
    median_adaptive: {max_k: 7}
    median_temporal: {k: 3, frames: 3}         # spatio-temporal median (Cyganek & Gongola 2018)
    # tile 672: a 640x360 frame with its mirrored border (the schema's `border`, against the
    # model's own edge effect: 672x384) is one tile (the tiny model needs ~1.6 GB there), so no pixel is
    # computed twice; 448/192 (the schema's default, for larger frames) ran 2 tiles, 1.4x the pixels.
    # overlap 192: where frames are tiled, a tile's edge effect (~40 px deep) falls where the
    # feathering gives it no weight (its outer quarter), so tiled = untiled within 1e-4 (2e-5 measured)
    bvimamba: {kind: model, checkpoint: results/train/model.pt, tile: 672, overlap: 192, batch: 1}
    # bem: {kind: external, command: "python /opt/BEM/infer.py --input {input} --output {output}"}
  keep: []         # [[x, y, w, h], ...]: burnt-in overlays (timestamp, depth) every method leaves as recorded
  preview: true
  stills: 3

# ---------------------------------------------------------------- metrics
# Every enhance method on every evaluation sequence -> results/metrics/{method}/{sequence}/,
# summary table results/metrics/summary.csv/.json. Every key: workflow/schemas/config.schema.yaml.
metrics:
  # one thread a job, two jobs side by side (-j2): a metrics job keeps about one core busy at
  # 2 threads (CPU time 0.9x its wall), so one each runs the 14 jobs ~20 % sooner; and pycolmap
  # at one thread is deterministic: the same SfM and dense figures every run (at 2 they
  # wander: 342,042, 341,922 and 342,012 dense points in three runs of 'none' on eval_heavy)
  threads: 1
  max_frames: 0              # 0 = every frame of the sequence
  features:
    detector: sift           # never capped by a feature budget (sift | orb)
    stride: 1
    ratio: 0.8               # Lowe's ratio test
    ransac: magsac           # essential matrix with intrinsics, fundamental matrix without
    ransac_threshold_px: 1.0
  sfm:
    stride: 3                # SfM on every 3rd frame ...
    max_images: 40           # ... at most 40 of them
    max_image_size: 640
    max_num_features: 2048
    overlap: 4
    camera_model: OPENCV     # estimated when the recording has no intrinsics.json
    restarts: 3              # mapper seeds; the best run is kept (one seed in four bent eval_light's trajectory)
  dense:
    backend: auto            # colmap (PatchMatch, CUDA) when pycolmap has CUDA, else cpu (plane sweep)
    scale: 0.5
    num_depths: 48
    voxel: 0.004             # fusion voxel, fraction of the median scene depth
    outlier_neighbors: 16
    outlier_std: 2.0
  groundtruth:
    cloud_tolerance: 0.02    # fraction of the median true depth
    depth_tolerance: 0.02

report:
  thumbnails: 4
