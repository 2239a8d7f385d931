$schema: "https://json-schema.org/draft/2020-12/schema"
title: marinesnow workflow configuration
description: >
  Validated when the workflow starts (defaults filled in). Times are "HH:MM:SS.mmm"
  strings or plain seconds; paths are relative to the repository root.
type: object
additionalProperties: false

$defs:
  time:
    description: HH:MM:SS.mmm, MM:SS.mmm or seconds
    oneOf:
      - type: number
        minimum: 0
      - type: string
        pattern: '^(\d+:)?(\d{1,2}:)?\d{1,2}(\.\d+)?$'
  id:
    type: string
    pattern: '^[A-Za-z0-9][A-Za-z0-9_.-]*$'
  clip:
    type: object
    additionalProperties: false
    required: [recording, start, end]
    properties:
      recording: {type: string, description: a key of 'recordings'}
      start: {$ref: "#/$defs/time"}
      end: {$ref: "#/$defs/time"}
  box:
    description: "[x, y, w, h] in pixels of the recording"
    type: array
    items: {type: integer, minimum: 0}
    minItems: 4
    maxItems: 4
  keep:
    description: >
      [x, y, w, h] boxes (pixels of the recording) that every method leaves exactly as they are:
      what the camera burns into the picture (timestamp, depth, heading, logo), which is neither
      scene nor snow
    type: array
    items: {$ref: "#/$defs/box"}
  eval_clip:
    type: object
    additionalProperties: false
    required: [recording, start, end]
    properties:
      recording: {type: string, description: a key of 'recordings'}
      start: {$ref: "#/$defs/time"}
      end: {$ref: "#/$defs/time"}
      keep:
        $ref: "#/$defs/keep"
        description: "this sequence's overlay boxes, in place of enhance.keep ([] keeps nothing)"

  odd:
    description: an odd integer of at least 3
    type: integer
    minimum: 3
    not: {multipleOf: 2}
  # The settings of each enhancement method kind, with their defaults: the workflow
  # (enhance.methods.ID) and `marinesnow enhance --set KEY=VALUE` are both checked here.
  methods:
    none:
      type: object
      additionalProperties: false
      properties:
        kind: {const: none}
    median_spatial:
      type: object
      additionalProperties: false
      properties:
        kind: {const: median_spatial}
        k: {$ref: "#/$defs/odd", default: 3, description: "window size (odd) of the median"}
    median_adaptive:
      type: object
      additionalProperties: false
      properties:
        kind: {const: median_adaptive}
        max_k: {$ref: "#/$defs/odd", default: 7, description: "largest window (odd) of the adaptive median"}
    median_temporal:
      type: object
      additionalProperties: false
      properties:
        kind: {const: median_temporal}
        k: {$ref: "#/$defs/odd", default: 3, description: "spatial window size (odd)"}
        frames:
          type: integer
          minimum: 1
          not: {multipleOf: 2}
          default: 3
          description: "an odd number of frames: the temporal window, centred on the enhanced frame"
    model:
      type: object
      additionalProperties: false
      properties:
        kind: {const: model}
        checkpoint: {type: string, description: "the trained model.pt (in the workflow: results/train/model.pt unless set; outside it the shipped weights, resources/weights/tiny.pt)"}
        tile: {type: integer, minimum: 32, default: 448, description: "tile size in pixels"}
        overlap:
          type: integer
          minimum: 0
          default: 192
          description: >
            tile overlap in pixels, smaller than the tile. 192: a tile's edge effect reaches
            ~40 px in and the feathering gives its outer quarter no weight, so no seam shows;
            the selective scan still makes tiles differ from one pass by up to about a grey
            level (see enhance/tiling.py; without overlap the seam is ~15 levels)
        batch: {type: integer, minimum: 1, default: 1, description: "tiles per forward pass"}
        border:
          type: integer
          minimum: 0
          default: 8
          description: >
            each frame is first mirrored at least this many pixels out on every side, and on to
            the model's multiple (which it would otherwise reach by replicating the edge), and
            cropped after, so the model's padding is not at the scene's edge. The hard-negative
            candidate changed up to 0.021 % of a snow-free frame with 0 (all of it at the frame's
            edge), 0.0043 % with 8 or 16. A 640x360 frame becomes 672x384 (+5 % pixels over the
            384 rows the model pads to anyway); a frame is one tile if tile >= that size
        cache: {type: boolean, default: true, description: "reuse each frame's features across the windows it is in"}
        device: {type: string, pattern: '^(cpu|cuda(:\d+)?)$', description: "cpu, cuda, cuda:1 ... (default: cuda if available)"}
    external:
      type: object
      additionalProperties: false
      required: [command]
      properties:
        kind: {const: external}
        command:
          type: string
          description: "shell command with {input} and {output} placeholders (filled in shell-quoted)"

properties:
  seed:
    type: integer
    default: 0
    description: master seed; every random choice of the pipeline derives from it

  # ------------------------------------------------ simulate (owner: sim)
  simulate:
    type: object
    default: {}
    additionalProperties: false
    description: >
      Synthetic recordings rendered by the 'simulate' rule (marinesnow.sim): snowy video, its
      clean twin, camera poses (TUM), intrinsics, depth and the snow layer's ground truth, in
      {out_dir}/{name}/. A recording is rendered when a rule needs its files (or by
      'marinesnow simulate'). Every key of a recording is optional: defaults come from the
      preset, then from marinesnow.sim.presets.DEFAULTS, and are checked there.
    properties:
      out_dir:
        type: string
        minLength: 1
        default: resources/demo
        description: folder of the rendered recordings (one subfolder per name)
      recordings:
        type: object
        default: {}
        description: name -> recording spec
        propertyNames: {$ref: "#/$defs/id"}
        additionalProperties:
          type: object
          additionalProperties: false
          description: one synthetic recording (values outside the ranges below are refused with the key named)
          properties:
            preset: {enum: [demo, paper], description: "frame size and rate: demo 640x360 @ 10 fps (default), paper 2048x1080 @ 25 fps"}
            path: {enum: [survey, hover], description: "survey: along the pipeline at speed_mps with gentle yaw, pitch and heave (default); hover: static camera"}
            duration_s: {type: number, exclusiveMinimum: 0, description: "length in seconds (default 10)"}
            fps: {type: number, exclusiveMinimum: 0, description: frame rate (default from the preset)}
            width: {type: integer, minimum: 16, description: frame width (default from the preset)}
            height: {type: integer, minimum: 16, description: frame height (default from the preset)}
            start_x_m: {type: number, description: "where along the pipeline the recording starts: the region of the scene (default 0)"}
            path_seed: {type: integer, minimum: 0, description: "seed of the vehicle's wobble (default 0)"}
            depth_every: {type: integer, minimum: 0, description: "store depth for every n-th frame; 0 none (default 10)"}
            max_range_m: {type: number, exclusiveMinimum: 0, description: "z-depth beyond which rays count as open water (default 9)"}
            exposure_s: {type: number, exclusiveMinimum: 0, description: "shutter time: the motion blur of the snow (default 0.02)"}
            optional: {type: boolean, description: "true: 'marinesnow simulate' renders it only when named with --only (default false)"}
            delivery:
              type: object
              additionalProperties: false
              description: >-
                video.mp4, the snowy recording as ROV footage is delivered (H.264 yuv420p in MP4),
                beside the lossless video.mkv; the clean twin and the ground truth stay lossless
              properties:
                crf: {type: integer, minimum: 0, maximum: 51, description: "x264 constant rate factor (default 23)"}
                gop: {type: integer, minimum: 1, description: "keyframe interval in frames (default 25)"}
            camera:
              type: object
              additionalProperties: false
              description: the vehicle and its camera
              properties:
                hfov_deg: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 170, description: "horizontal field of view in water (default 72)"}
                altitude_m: {type: number, exclusiveMinimum: 0, description: "height above the mean seabed (default 1.7)"}
                lateral_m: {type: number, description: "offset from the pipeline axis, negative to its right (default -1.4)"}
                heading_deg: {type: number, description: "yaw from the pipeline direction, positive towards it (default 20)"}
                pitch_deg: {type: number, description: "down-tilt (default 36)"}
                speed_mps: {type: number, minimum: 0, description: "survey speed (default 0.33)"}
                jitter_px: {type: number, minimum: 0, description: "hover: RMS attitude jitter in pixels (default 0)"}
                wander:
                  type: object
                  additionalProperties: false
                  description: "survey wobble amplitudes (defaults: yaw 4, pitch 2.5, roll 1.2 deg; heave 0.08, sway 0.12 m; speed 20 %)"
                  properties:
                    yaw_deg: {type: number, minimum: 0}
                    pitch_deg: {type: number, minimum: 0}
                    roll_deg: {type: number, minimum: 0}
                    heave_m: {type: number, minimum: 0}
                    sway_m: {type: number, minimum: 0}
                    speed_frac: {type: number, minimum: 0}
            optics:
              type: object
              additionalProperties: false
              properties:
                focus_m: {type: number, exclusiveMinimum: 0, description: "focus distance (default 1.6)"}
                aperture_m: {type: number, minimum: 0, description: "effective aperture diameter: defocus blur of near particles (default 0.012)"}
                psf_mrad: {type: number, minimum: 0, description: "lens blur, angular radius (default 1.2)"}
            scene:
              type: object
              additionalProperties: false
              description: the seabed, pipeline, cable and jacket (one scene per seed; recordings share it)
              properties:
                seed: {type: integer, minimum: 0, description: "scene seed (default 0)"}
                seabed:
                  enum: [sand, mud, rock, vegetation]
                  description: >-
                    the seabed's kind (default sand): its palette and relief, and the defaults of
                    ripples and rocks (marinesnow.sim.presets.SEABEDS; keys given here win)
                grid_m: {type: number, exclusiveMinimum: 0, description: "heightfield grid spacing (default 0.02)"}
                pipeline:
                  type: object
                  additionalProperties: false
                  properties:
                    radius_m: {type: number, exclusiveMinimum: 0}
                    burial_m: {type: number, minimum: 0}
                    meander_m: {type: number, minimum: 0}
                    meander_period_m: {type: number, exclusiveMinimum: 0}
                    joint_spacing_m: {type: number, exclusiveMinimum: 0}
                cable:
                  type: object
                  additionalProperties: false
                  properties:
                    radius_m: {type: number, exclusiveMinimum: 0}
                    offset_m: {type: number}
                legs:
                  type: object
                  additionalProperties: false
                  properties:
                    first_x_m: {type: number}
                    spacing_m: {type: number, exclusiveMinimum: 0}
                    offset_m: {type: number}
                    radius_m: {type: number, exclusiveMinimum: 0}
                    brace_radius_m: {type: number, exclusiveMinimum: 0}
                ripples:
                  type: object
                  additionalProperties: false
                  properties:
                    wavelength_m: {type: number, exclusiveMinimum: 0}
                    height_m: {type: number, minimum: 0}
                rocks:
                  type: object
                  additionalProperties: false
                  properties:
                    cobbles_per_m2: {type: number, minimum: 0}
                    boulders_per_100m2: {type: number, minimum: 0}
                    life_per_m2: {type: number, minimum: 0}
            water:
              type: object
              additionalProperties: false
              properties:
                type:
                  enum: [coastal, oceanic, turbid]
                  description: >-
                    the water's kind, the defaults of the keys below (marinesnow.sim.presets.WATERS;
                    keys given here win): coastal green (default), clear blue oceanic, brown turbid
                attenuation_per_m: {type: array, items: {type: number}, minItems: 3, maxItems: 3, description: "beam attenuation (R, G, B) per metre, red largest (default [0.6, 0.26, 0.3])"}
                backscatter_per_m: {type: array, items: {type: number}, minItems: 3, maxItems: 3, description: "scattering coefficient (R, G, B) per metre: the veil (default [0.015, 0.03, 0.03])"}
                phase_g: {type: number, minimum: 0, exclusiveMaximum: 1, description: "Henyey-Greenstein asymmetry (default 0.8)"}
                ambient: {type: array, items: {type: number}, minItems: 3, maxItems: 3, description: "radiance of open water from residual daylight"}
            lamps:
              type: object
              additionalProperties: false
              description: two vehicle lamps beside the camera (inverse-square falloff, hot spot and flood cone)
              properties:
                separation_m: {type: number, minimum: 0}
                above_m: {type: number}
                forward_m: {type: number}
                toe_out_deg: {type: number}
                tilt_down_deg: {type: number}
                power: {type: number, exclusiveMinimum: 0}
                spot_deg: {type: number, exclusiveMinimum: 0}
                beam_deg: {type: number, exclusiveMinimum: 0}
                spot_fraction: {type: number, minimum: 0, maximum: 1}
                colour: {type: array, items: {type: number}, minItems: 3, maxItems: 3}
            randomise:
              type: object
              additionalProperties: false
              description: >-
                seeded randomisation of the vehicle, so that training sees many lamp layouts and
                altitudes (marinesnow.sim.randomise): off by default (the lamps section's pair and
                camera.altitude_m, unchanged bytes); the draws are recorded in meta.json
              properties:
                seed: {type: integer, minimum: 0, description: "seed of the draws (default 0)"}
                lamps: {type: boolean, description: "true: a random lamp layout instead of the symmetric pair (default false)"}
                lamp_count: {type: array, items: {type: integer, minimum: 1}, minItems: 2, maxItems: 2, description: "[low, high]: how many lamps (default [1, 4])"}
                lamp_box_m: {type: array, items: {type: number, minimum: 0}, minItems: 2, maxItems: 2, description: "(width, height) of the box around the camera the lamps sit in, lamps.forward_m ahead (default [0.8, 0.4])"}
                lamp_aim_deg: {type: number, minimum: 0, description: "each lamp's toe-out and tilt off lamps.toe_out_deg / tilt_down_deg, uniform within this (default 10)"}
                lamp_power: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 2, maxItems: 2, description: "[low, high]: each lamp's power as a factor of lamps.power (default [0.5, 1.5])"}
                altitude_range_m: {type: array, items: {type: number, minimum: 0}, minItems: 2, maxItems: 2, description: "[low, high] with low < high: the camera's altitude uniform in it; else camera.altitude_m (default [0, 0])"}
            sensor:
              type: object
              additionalProperties: false
              properties:
                seed: {type: integer, minimum: 0, description: "seed of the sensor noise and the flicker (default 0)"}
                exposure: {type: number, exclusiveMinimum: 0, description: "relative to the automatic exposure (default 1)"}
                white: {type: number, exclusiveMinimum: 0, description: "tone curve: the scene value shown as white (default 3)"}
                white_balance: {type: array, items: {type: number}, minItems: 3, maxItems: 3}
                vignetting: {type: number, minimum: 0, maximum: 1, description: "relative light loss in the corners (default 0.55)"}
                noise_shot: {type: number, minimum: 0, description: "noise variance per unit signal, display scale"}
                noise_read: {type: number, minimum: 0, description: "noise floor (std), display scale"}
                flicker: {type: number, minimum: 0, description: "relative std of the lamps' exposure flicker (default 0.008)"}
                flicker_tau_s: {type: number, exclusiveMinimum: 0}
                exposure_drift: {type: number, minimum: 0, description: "auto-exposure hunting: relative std of the exposure, a damped swing (default 0.04)"}
                exposure_drift_tau_s: {type: number, exclusiveMinimum: 0, description: "damping time of the auto-exposure's swings (period twice that) (default 2)"}
                wb_drift: {type: number, minimum: 0, description: "white balance drift: relative std of the red and blue gains (default 0.015)"}
                wb_drift_tau_s: {type: number, exclusiveMinimum: 0, description: "correlation time of the white balance drift (default 5)"}
                metering: {type: number, minimum: 0, maximum: 1, description: "auto-exposure metered from the scene: each frame's mean exposed green brought towards metering_target by (target/mean)^metering, so a bright close seabed darkens and open water brightens; 0 off (default 0)"}
                metering_target: {type: number, exclusiveMinimum: 0, description: "the mean exposed green (scene-linear) the metering aims for (default 0.15, about what the demo scenes give at their fixed exposure)"}
                readout_s: {type: number, minimum: 0, description: "rolling shutter: the time the sensor takes to read its rows out, top to bottom (row time readout_s / height); the scene seen by each row from the vehicle's pose at its time (the particles are not skewed); 0 a global shutter (default 0)"}
            snow:
              type: object
              additionalProperties: false
              description: the marine snow particles
              properties:
                seed: {type: integer, minimum: 0, description: "particle seed (default 1)"}
                density_per_m3: {type: number, minimum: 0, description: "particles (of any size in range) per cubic metre (default 20)"}
                size_min_mm: {type: number, exclusiveMinimum: 0, description: "smallest diameter (default 0.4)"}
                size_max_mm: {type: number, exclusiveMinimum: 0, description: "largest diameter (default 15)"}
                size_slope: {type: number, minimum: 0, description: "power-law exponent of the size distribution, n(d) ~ d^-slope (default 2.7)"}
                albedo_median: {type: number, exclusiveMinimum: 0, maximum: 1}
                albedo_sigma: {type: number, minimum: 0, description: log-normal spread of the particles' albedo}
                current_mps: {type: array, items: {type: number}, minItems: 3, maxItems: 3, description: "uniform current (world x, y, z) (default [0.03, 0.012, 0])"}
                sink_mps: {type: number, minimum: 0, description: "sinking speed: near-neutral buoyancy (default 0.002)"}
                turbulence_mps: {type: number, minimum: 0, description: "RMS turbulent velocity per axis (default 0.012)"}
                turbulence_tau_s: {type: number, exclusiveMinimum: 0, description: "correlation time of the turbulent velocities (default 1.5)"}
                class_edges_mm:
                  type: array
                  items: {type: number, exclusiveMinimum: 0}
                  minItems: 2
                  maxItems: 2
                  description: size classes for the particle cubes (upper diameters)
                box_m:
                  type: array
                  items: {type: number, exclusiveMinimum: 0}
                  minItems: 3
                  maxItems: 3
                  description: side of each size class's cube around the camera
                near_m: {type: number, minimum: 0, description: "no particle closer than this (the port)"}
                visible_threshold: {type: number, minimum: 0, description: "display contrast (0-1) from which a particle counts as visible in snow.npz (default 0.012)"}
                rim: {type: number, minimum: 0, description: "bokeh rim brightening of defocused discs"}
                haze_m2:
                  type: number
                  minimum: 0
                  description: >-
                    the snow's fine, unresolved material: scattering coefficient (1/m) it adds per
                    particle per cubic metre, so the lamps' backscatter cone brightens with the
                    density and its gusts; in the clean twin too (it is turbidity, not removable particles) (default 4e-5: 0.024/m at 600/m^3)
                shape:
                  type: object
                  additionalProperties: false
                  description: >-
                    outlines and translucency: each particle an ellipse of its own aspect and
                    orientation with an irregular (lumpy) edge, rounded by defocus; a few fibres
                  properties:
                    aspect_sigma: {type: number, minimum: 0, description: "flocs' length/width = exp(|N(0, sigma)|) (default 0.35)"}
                    fibre_fraction: {type: number, minimum: 0, maximum: 1, description: "fraction of fibres and chains (default 0.06)"}
                    fibre_aspect: {type: number, minimum: 1, description: "fibres' largest length/width (default 6)"}
                    lumpiness: {type: number, minimum: 0, description: "irregularity of the outline (default 0.25)"}
                    opacity_min: {type: number, minimum: 0, maximum: 1, description: "opacity uniform in [opacity_min, 1] (default 0.4)"}
                gusts:
                  type: object
                  additionalProperties: false
                  description: >-
                    snow density that changes over seconds: a log-normal factor in time (gusts) times
                    one in space (patches that drift with the water), both of mean 1, so
                    density_per_m3 stays the mean; log_std 0 and patchiness 0 give steady snow
                  properties:
                    seed: {type: integer, minimum: 0, description: "the gusts' own seed, so that snow.seed changes the particles alone, not the haze of the clean twin (default 0)"}
                    log_std: {type: number, minimum: 0, description: "spread of log density over time (default 0.35; 0.5 moves the count ~3x over 20 s)"}
                    tau_s: {type: number, exclusiveMinimum: 0, description: "correlation time of the gusts (default 3)"}
                    patchiness: {type: number, minimum: 0, description: "spread of log density in space (default 0.25)"}
                    patch_m: {type: number, exclusiveMinimum: 0, description: "size of the patches (default 2)"}

  recordings:
    type: object
    description: id -> recording (a video file, or a folder of frames with an fps)
    minProperties: 1
    propertyNames: {$ref: "#/$defs/id"}
    additionalProperties:
      type: object
      additionalProperties: false
      required: [path]
      properties:
        path: {type: string, minLength: 1}
        fps:
          type: number
          exclusiveMinimum: 0
          description: frame rate of a frame folder (ignored for video files)

  clean_clips:
    type: object
    description: minimal-snow reference clips (the pseudo ground truth)
    default: {}
    propertyNames: {$ref: "#/$defs/id"}
    additionalProperties: {$ref: "#/$defs/clip"}

  snow_clips:
    type: object
    description: snowy clips with a static background (the snow-mask source)
    default: {}
    propertyNames: {$ref: "#/$defs/id"}
    additionalProperties:
      type: object
      additionalProperties: false
      required: [recording, start, end]
      properties:
        recording: {type: string}
        start: {$ref: "#/$defs/time"}
        end: {$ref: "#/$defs/time"}
        patches:
          description: "'auto' (search for static windows) or a list of [x, y, w, h] boxes"
          default: auto
          oneOf:
            - const: auto
            - type: array
              minItems: 1
              items: {$ref: "#/$defs/box"}

  eval_sequences:
    type: object
    description: sequences that are enhanced and measured
    default: {}
    propertyNames: {$ref: "#/$defs/id"}
    additionalProperties: {$ref: "#/$defs/eval_clip"}

  clips:
    type: object
    default: {}
    additionalProperties: false
    properties:
      preview:
        type: boolean
        default: true
        description: also write an H.264 preview beside each lossless clip

  # ------------------------------------------------ masks (owner: dataset stage)
  masks:
    type: object
    default: {}
    additionalProperties: false
    description: snow masks M_t = I_t - I_med from the static patches of the snow clips
    properties:
      patch_size:
        type: array
        items: {type: integer, minimum: 8}
        minItems: 2
        maxItems: 2
        default: [183, 200]
        description: "[w, h] of the windows 'auto' searches for (the paper: 550x600 at 2048x1080)"
      max_patches:
        type: integer
        minimum: 1
        default: 3
        description: "'auto' keeps at most this many non-overlapping windows per snow clip"
      mode:
        enum: [signed, positive]
        default: signed
        description: "signed: M_t = I_t - I_med (the paper); positive: negative residuals clamped to 0"
      memory_mb:
        type: integer
        minimum: 16
        default: 1024
        description: memory budget of the temporal median (larger stacks are processed in row bands)
      snow_threshold:
        type: number
        minimum: 0
        default: 12
        description: grey levels; a mask pixel whose luma exceeds this counts as snow (statistics)
      min_particle_area:
        type: integer
        minimum: 1
        default: 1
        description: pixels; smaller connected components are not counted as particles
      analysis_frames:
        type: integer
        minimum: 3
        default: 600
        description: the patch search looks at every k-th frame so that at most this many are analysed
      auto:
        type: object
        default: {}
        additionalProperties: false
        description: the static-patch search (also checks configured boxes)
        properties:
          scale: {type: integer, minimum: 1, default: 4, description: analysis at 1/scale resolution, grey}
          stride: {type: integer, minimum: 1, default: 16, description: pixels between candidate windows}
          delta: {type: number, minimum: 0, default: 10, description: grey levels above/below the median that count as snow/dark}
          max_change: {type: number, minimum: 0, default: 2.0, description: "grey levels: a pixel moves if its temporal MAD exceeds this"}
          max_drift: {type: number, minimum: 0, default: 3.0, description: "grey levels: ... or if a third of the clip's median differs by more"}
          max_moving: {type: number, minimum: 0, maximum: 1, default: 0.02, description: largest fraction of moving pixels in a static window}
          max_dark: {type: number, minimum: 0, maximum: 1, default: 0.01, description: largest fraction of pixel-frames darker than the median by delta (foreground)}
          min_snow: {type: number, minimum: 0, maximum: 1, default: 0.0005, description: least fraction of pixel-frames brighter by delta (the window must hold snow)}

  # ------------------------------------------------ dataset (owner: dataset stage)
  dataset:
    type: object
    default: {}
    additionalProperties: false
    description: the seeded composition plan (manifest) and the on-the-fly pair dataset
    properties:
      seed:
        type: [integer, "null"]
        default: null
        description: seed of the composition plan; null uses the top-level seed
      frames:
        type: integer
        minimum: 1
        default: 5
        description: snowy frames per item, centred on the pair's frame (odd)
      mask_continuation:
        enum: [pingpong, loop, none]
        default: pingpong
        description: how a mask sequence shorter than a sequence continues (none forbids such masks)
      splits:
        type: object
        default: {}
        additionalProperties: false
        properties:
          train:
            type: object
            default: {}
            additionalProperties: false
            properties:
              sequences: {type: integer, minimum: 0, default: 24, description: number of sequences}
              length: {type: integer, minimum: 1, default: 40, description: frames (pairs) per sequence}
          test:
            type: object
            default: {}
            additionalProperties: false
            properties:
              sequences: {type: integer, minimum: 0, default: 2}
              length: {type: integer, minimum: 1, default: 40}
      holdout:
        type: object
        default: {}
        additionalProperties: false
        description: clips used only by the test split (empty lists - both splits draw from all)
        properties:
          clean: {type: array, items: {type: string}, default: [], description: clean clip ids}
          masks: {type: array, items: {type: string}, default: [], description: "snow clip ids, or mask ids '<clip>/p<k>'"}
      augment:
        type: object
        default: {}
        additionalProperties: false
        description: training items
        properties:
          crop: {type: [integer, "null"], minimum: 8, default: 128, description: "random crop side (the paper: 512); null - the whole pair"}
          hflip: {type: boolean, default: true}
          vflip: {type: boolean, default: false}
          colour:
            type: object
            default: {}
            additionalProperties: false
            description: >
              colour augmentation of the clean frames before the snow is composited (the same
              draw for all frames of an item, so the snow layer stays exact): so the model sees
              many waters, not the demo's one palette
            properties:
              enabled: {type: boolean, default: true}
              brightness: {type: number, minimum: 0, maximum: 1, default: 0.3, description: "gain drawn in [1 - b, 1 + b]"}
              white_balance: {type: number, minimum: 0, maximum: 1, default: 0.25, description: "per-channel gain drawn in [1 - w, 1 + w]"}
              gamma: {type: number, minimum: 0, maximum: 1, default: 0.3, description: "gamma drawn log-uniformly in [1 / (1 + g), 1 + g]"}
              offset: {type: number, minimum: 0, maximum: 64, default: 12, description: "per-channel offset in grey levels drawn in [-o, o] (haze, black level)"}
          snow:
            type: object
            default: {}
            additionalProperties: false
            description: >
              heavier and denser snow than the masks hold (training items only): each item's layer
              is the sum of 1 to `layers` snow layers (the drawn mask, then the same mask rotated by
              180 degrees or mirrored, at other random frames, their pixels over `floor` levels), its contrast above `floor` levels times a
              gain drawn in `gain`. Real
              footage ranges from a few flakes to blizzards; one hover clip's masks are the light
              end (0.3 % of pixels over 30 levels), and a model that has seen only light snow gains
              little on heavy snow
            properties:
              gain:
                type: array
                items: {type: number, minimum: 0, maximum: 8}
                minItems: 2
                maxItems: 2
                default: [1.0, 1.0]
                description: "[low, high]: the snow layer's gain, drawn uniformly per item"
              layers: {type: integer, minimum: 1, maximum: 3, default: 1, description: "at most this many snow layers per item (drawn uniformly in 1..layers)"}
              floor: {type: number, minimum: 0, maximum: 64, default: 8, description: "grey levels of the layer that the gain leaves alone (the masks' sensor noise); the gain scales the contrast above it"}
              free: {type: number, minimum: 0, maximum: 1, default: 0.0, description: "share of training items with no snow at all (input = target): hard negatives that teach the model to leave a frame without snow as it is"}
              overlay: {type: number, minimum: 0, maximum: 1, default: 0.0, description: "share of training items with burnt-in text (a timecode whose frame digits change every frame, a depth and heading line) in both the input frames and the target: bright, thin, transient and not snow (dataset/overlay.py)"}
          codec:
            type: object
            default: {}
            additionalProperties: false
            description: >
              the delivery codec (training items only, dataset/codec.py): a share of items goes
              through H.264 (libx264, yuv420p) at a CRF drawn per item, the composed snowy window
              as the input and, at the same settings, the clean window, whose centre is the target
              within `dilate` pixels of the snow (elsewhere the target is the coded input itself).
              Footage reaches a user compressed, and the codec smears thin flakes into their blocks
              and loses their colour to 4:2:0; pairs composed after decoding never show snow that
              way
            properties:
              share: {type: number, minimum: 0, maximum: 1, default: 0.0, description: "share of training items through the codec (0: none)"}
              crf:
                type: array
                items: {type: integer, minimum: 0, maximum: 51}
                minItems: 2
                maxItems: 2
                default: [18, 28]
                description: "[low, high]: the x264 constant rate factor, drawn uniformly per item (23 is x264's default and the demo's delivery)"
              dilate: {type: integer, minimum: 0, maximum: 16, default: 4, description: "pixels around the composed snow (over 10 grey levels) where the target is the coded clean frame: the codec smears a flake over its 4x4 or 8x8 block"}
      test_crop:
        type: [integer, "null"]
        minimum: 8
        default: null
        description: centre crop of test items; null - the whole pair
      report_examples:
        type: integer
        minimum: 1
        maximum: 8
        default: 3
        description: rows of (mask | clean | composed) examples in the report
  train:
    type: object
    description: >
      Training BVI-Mamba (workflow/rules/train.smk). The defaults are the paper's recipe
      (L1 loss, Adam, lr 1e-4, batch 1, 20 epochs, the 'paper' preset); the crop and flips of
      the training patches come from dataset.augment.
    default: {}
    additionalProperties: false
    properties:
      preset:
        enum: [paper, tiny]
        default: paper
        description: model configuration (marinesnow.models.presets.PRESETS)
      model:
        type: object
        default: {}
        description: "overrides of the preset's fields, e.g. {depths: [2, 2, 2, 2]} or {head: image} (the paper's output head)"
      init:
        type: [string, "null"]
        default: null
        description: >
          weights to start from (fine-tuning): a model file, or 'shipped' for the shipped
          pre-trained weights of the preset (resources/weights/<preset>.pt); null - from scratch
      ship_floor:
        type: ["number", "null"]
        minimum: 0
        exclusiveMaximum: 1
        default: null
        description: >
          the gate floor model.pt ships with (a gated model's model.alpha_floor, an inference
          knob on the same weights), set at the last step and validated there: train at a low
          floor so that the alpha learns below it, ship at a high one so that the gate acts only
          where it is sure (how the shipped weights were made: config/pretrain-bounded-id3.yaml's
          pretrain.alpha_floor); null - ship the training floor
      loss:
        type: object
        default: {}
        additionalProperties: false
        description: >
          the training loss (marinesnow.train.loss): 'l1' is the paper's; 'harmless' adds an
          identity term off the snow (the composed snow layer M_t = snowy - clean of each pair
          says where the snow is), a texture term (image gradients) and the snow alpha's
          cross-entropy (gated head)
        properties:
          kind: {enum: [l1, harmless], default: harmless}
          identity: {type: number, minimum: 0, default: 1.0, description: "weight of mean |out - input| off the snow"}
          texture: {type: number, minimum: 0, default: 0.5, description: "weight of L1 between image gradients of out and clean"}
          alpha: {type: number, minimum: 0, default: 0.1, description: "weight of the alpha's cross-entropy against the snow region"}
          alpha_pos_weight: {type: number, exclusiveMinimum: 0, default: 1.0, description: "weight of the snow pixels in the alpha's cross-entropy (snow is a few per cent of a frame; 10 opens the gate sooner)"}
          restore: {type: number, minimum: 0, default: 0, description: "weight of L1 between the gated head's restoration before the gate and clean, on the snow region (0: the restoration learns only through the gate)"}
          alpha_threshold: {type: [number, "null"], minimum: 0, default: null, description: "grey levels of |M_t| above which the alpha's target is snow (null: snow_threshold); the flakes, not the masks' faint haze"}
          restore_on: {enum: [snow, both], default: snow, description: "where the restore term applies: the snow region, or both the snow region and the rest of the frame, each its own mean (the restoration is then the identity off the snow as well)"}
          snow_threshold: {type: number, minimum: 0, default: 10, description: "grey levels of |M_t| above which a pixel is snow (the masks carry a few levels of noise)"}
          dilate: {type: integer, minimum: 0, default: 1, description: "pixels the snow region is grown by"}
      steps:
        type: [integer, "null"]
        minimum: 1
        default: null
        description: optimizer steps; give this or epochs
      epochs:
        type: [integer, "null"]
        minimum: 1
        default: 20
        description: passes over the training pairs; used when steps is null
      batch_size:
        type: integer
        minimum: 1
        default: 1
        description: pairs per step per GPU
      lr:
        type: number
        exclusiveMinimum: 0
        default: 0.0001
        description: Adam learning rate (constant)
      betas:
        type: array
        items: {type: number, minimum: 0, exclusiveMaximum: 1}
        minItems: 2
        maxItems: 2
        default: [0.9, 0.999]
      val_every:
        type: integer
        minimum: 0
        default: 1000
        description: steps between validations on the test split (0 = only at the end)
      val_items:
        type: [integer, "null"]
        minimum: 1
        default: null
        description: test pairs per validation (null = all)
      val_patch:
        type: [integer, "null"]
        minimum: 16
        default: null
        description: centre crop of the test pairs (null = dataset.test_crop)
      checkpoint_every:
        type: integer
        minimum: 0
        default: 1000
        description: steps between checkpoints (0 = only at the end)
      keep_checkpoints:
        type: integer
        minimum: 0
        default: 2
        description: newest checkpoints kept (0 = all)
      workers:
        type: integer
        minimum: 0
        default: 0
        description: DataLoader worker processes
      seed:
        type: [integer, "null"]
        default: null
        description: training seed (null = the top-level seed)
      device:
        type: string
        pattern: '^(auto|cpu|cuda(:\d+)?)$'
        default: auto
        description: auto picks CUDA when present
      amp:
        type: boolean
        default: true
        description: mixed precision (bf16, else fp16 with loss scaling) on CUDA; ignored on the CPU
      gpus:
        type: integer
        minimum: 1
        default: 1
        description: "GPUs (processes, with device cpu); more than 1 runs one process each under torchrun (DDP: nccl on cuda, gloo on cpu)"
      threads:
        type: integer
        minimum: 1
        default: 2
        description: CPU threads of the rule (torch intra-op threads)
      scan_backend:
        enum: [auto, chunked, reference, mamba_ssm]
        default: auto
        description: selective-scan kernel (auto = mamba_ssm on CUDA when installed, else chunked)
      mem_mb:
        type: integer
        minimum: 100
        default: 8000
        description: memory hint for cluster executors
      runtime:
        type: integer
        minimum: 1
        default: 1440
        description: wall-time hint in minutes for cluster executors
  enhance:
    type: object
    default: {}
    additionalProperties: false
    properties:
      methods:
        type: object
        description: >
          method id -> settings; every evaluation sequence is enhanced with every method into
          results/enhanced/{id}/{sequence}.mkv. 'kind' defaults to the id.
        default: {none: {}}
        minProperties: 1
        propertyNames: {$ref: "#/$defs/id"}
        additionalProperties:
          description: "the settings of one method: 'kind' (default: the method's id) and that kind's keys ($defs.methods)"
          type: object
          properties:
            kind: {enum: [none, median_spatial, median_adaptive, median_temporal, model, external]}
      keep:
        $ref: "#/$defs/keep"
        default: []
        description: >
          overlay boxes every method leaves as they are, on every evaluation sequence (a sequence's
          own 'keep' replaces them); e.g. [[0, 0, 420, 36]] for a timestamp along the top left
      preview:
        type: boolean
        default: true
        description: also write an H.264 preview of every enhanced video
      stills:
        type: integer
        minimum: 0
        default: 3
        description: PNG stills per enhanced video
      threads:
        type: integer
        minimum: 1
        default: 1
        description: CPU threads per enhancement job (torch and OpenCV)
  # ------------------------------------------------ metrics (owner: metrics stage)
  metrics:
    type: object
    default: {}
    additionalProperties: false
    description: >
      SLAM-relevance metrics of every enhanced evaluation sequence (keypoints per frame,
      frame-to-frame matches, SfM, dense points) and ground-truth metrics where the recording
      has ground truth (PSNR/SSIM, ATE/RPE, dense-cloud accuracy)
    properties:
      threads:
        type: integer
        minimum: 1
        default: 1
        description: "CPU threads of one metrics job: the per-frame loops' (SIFT, PSNR/SSIM, change outside snow, plane sweeps), whose figures do not depend on it, and pycolmap's, whose do: at 1 its SfM is the same every run, at more its bundle adjustment rounds differently run to run (the demo's dense points vary by ~0.05 %)"
      max_frames:
        type: integer
        minimum: 0
        default: 0
        description: measure at most this many frames of a sequence (0 = all)
      features:
        type: object
        default: {}
        additionalProperties: false
        properties:
          detector:
            enum: [sift, orb]
            default: sift
            description: "keypoint detector, never capped by a feature budget (sift: nfeatures=0; orb: FAST threshold, no top-N)"
          stride: {type: integer, minimum: 1, default: 1, description: measure every k-th frame (pairs are consecutive measured frames)}
          sift_contrast_threshold: {type: number, exclusiveMinimum: 0, default: 0.04}
          sift_edge_threshold: {type: number, exclusiveMinimum: 0, default: 10.0}
          fast_threshold: {type: integer, minimum: 1, default: 20, description: "orb: FAST corner threshold (grey levels)"}
          ratio: {type: number, exclusiveMinimum: 0, maximum: 1, default: 0.8, description: Lowe's ratio test}
          ransac:
            enum: [magsac, ransac]
            default: magsac
            description: robust estimator of the essential (known intrinsics) or fundamental matrix
          ransac_threshold_px: {type: number, exclusiveMinimum: 0, default: 1.0, description: epipolar inlier threshold (pixels)}
          ransac_confidence: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1, default: 0.999}
          min_matches: {type: integer, minimum: 5, default: 8, description: fewer raw matches count as no inliers}
      sfm:
        type: object
        default: {}
        additionalProperties: false
        properties:
          stride: {type: integer, minimum: 1, default: 3, description: SfM on every k-th frame}
          max_images: {type: integer, minimum: 0, default: 40, description: "at most this many SfM images, evenly spaced (0 = no cap)"}
          max_image_size: {type: integer, minimum: 0, default: 640, description: "longest side for SfM (0 = native)"}
          max_num_features: {type: integer, minimum: 100, default: 2048, description: SIFT budget inside SfM (not a metric)}
          overlap: {type: integer, minimum: 1, default: 4, description: sequential matching with this many following images}
          camera_model:
            enum: [SIMPLE_PINHOLE, PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV]
            default: OPENCV
            description: >
              camera model SfM estimates when the recording has no intrinsics.json (on four 40-frame
              SUBVO windows OPENCV gave 1.7-10 cm ATE, SIMPLE_RADIAL 1.8-15 cm)
          min_num_inliers: {type: integer, minimum: 5, default: 15}
          init_min_num_inliers: {type: integer, minimum: 5, default: 50}
          init_min_tri_angle: {type: number, exclusiveMinimum: 0, default: 8.0, description: degrees}
          ba_global_ratio: {type: number, minimum: 1, default: 1.5, description: "global bundle adjustment when the model grew by this factor (COLMAP: 1.1)"}
          ba_global_max_iterations: {type: integer, minimum: 1, default: 20}
          ba_local_max_iterations: {type: integer, minimum: 1, default: 10}
          restarts:
            type: integer
            minimum: 1
            default: 3
            description: >
              mapper runs (seeds seed, seed+1, ...) over the same matches; the one with the most images
              registered, then the lowest reprojection error, is kept (one seed can settle into a bent
              trajectory: 2 of 8 on the demo's enhanced eval_light)
          verbose: {type: boolean, default: false, description: COLMAP's INFO log}
      dense:
        type: object
        default: {}
        additionalProperties: false
        properties:
          backend:
            enum: [auto, cpu, colmap]
            default: auto
            description: "cpu: plane sweep + open3d fusion; colmap: PatchMatch stereo (needs pycolmap with CUDA); auto: colmap when available"
          scale: {type: number, exclusiveMinimum: 0, maximum: 1, default: 0.5, description: image scale of the stereo}
          num_depths: {type: integer, minimum: 8, default: 48, description: planes per sweep}
          window: {type: integer, minimum: 3, default: 7, description: ZNCC window (odd, pixels)}
          search: {type: integer, minimum: 1, default: 3, description: registered frames per side considered as stereo partners}
          min_baseline: {type: number, minimum: 0, default: 0.03, description: partner baseline as a fraction of the median depth}
          min_zncc: {type: number, minimum: -1, maximum: 1, default: 0.6}
          min_texture: {type: number, minimum: 0, default: 2.0, description: grey-level std a window needs}
          consistency: {type: number, exclusiveMinimum: 0, default: 0.01, description: relative depth agreement with a neighbour's depth map}
          min_consistent: {type: integer, minimum: 0, default: 1, description: neighbours that must agree}
          voxel: {type: number, exclusiveMinimum: 0, default: 0.004, description: fusion voxel as a fraction of the median depth}
          outlier_neighbors: {type: integer, minimum: 0, default: 16, description: "statistical outlier removal (0 = off)"}
          outlier_std: {type: number, exclusiveMinimum: 0, default: 2.0}
          depth_margin: {type: number, minimum: 1, default: 1.3, description: sweep range = sparse depths' 1st-99th percentile widened by this factor}
      groundtruth:
        type: object
        default: {}
        additionalProperties: false
        properties:
          ate_correct_scale: {type: boolean, default: true, description: "ATE after evo's Sim(3) Umeyama alignment (evo_ape --align --correct_scale); false: SE(3), for a trajectory in metric scale"}
          ate_n_to_align: {type: integer, anyOf: [{const: -1}, {minimum: 2}], default: -1, description: "align on the first n (>= 2) poses only (evo_ape --n_to_align); -1: all"}
          rpe_delta: {type: integer, minimum: 1, default: 1, description: RPE offset in SfM images}
          cloud_tolerance: {type: number, exclusiveMinimum: 0, default: 0.02, description: "accuracy/completeness distance, fraction of the median true depth"}
          depth_tolerance: {type: number, exclusiveMinimum: 0, default: 0.02, description: relative depth error for 'dense_within_depth_tol'}
          reference_stride: {type: integer, minimum: 1, default: 2, description: pixel stride of the reference cloud from the true depth maps}


  report:
    type: object
    default: {}
    additionalProperties: false
    properties:
      title:
        type: string
        default: Marine snow removal — pipeline report
      thumbnails:
        type: integer
        minimum: 1
        maximum: 12
        default: 4
        description: frames shown per clip in the report
      thumbnail_width:
        type: integer
        minimum: 64
        default: 240
      smoothing:
        type: integer
        minimum: 1
        default: 5
        description: running mean (frames) of the per-frame keypoint and match plots
      feature_dots:
        type: integer
        minimum: 0
        default: 2
        description: radius (px) of the detected features drawn on the example frames; 0 draws none

required: [recordings]
