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

properties:
  seed:
    type: integer
    default: 0
    description: master seed; every random choice of the pipeline derives from it

  simulate:
    type: object
    description: synthetic demo recordings rendered by the 'simulate' rule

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
    additionalProperties: {$ref: "#/$defs/clip"}

  clips:
    type: object
    default: {}
    additionalProperties: false
    properties:
      preview:
        type: boolean
        default: true
        description: also write an H.264 preview beside each lossless clip

  masks: {type: object}
  dataset: {type: object}
  train: {type: object}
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
          type: object
          additionalProperties: false
          properties:
            kind:
              enum: [none, median_spatial, median_adaptive, median_temporal, model, external]
            k: {type: integer, minimum: 3, description: "window size (odd) of the median filters"}
            max_k: {type: integer, minimum: 3, description: "largest window of median_adaptive (odd)"}
            frames: {type: integer, minimum: 1, description: "temporal window of median_temporal (odd)"}
            checkpoint: {type: string, description: "model: the trained model.pt"}
            tile: {type: integer, minimum: 32, description: "model: tile size in pixels"}
            overlap: {type: integer, minimum: 0, description: "model: tile overlap in pixels (>= 32 recommended)"}
            batch: {type: integer, minimum: 1, description: "model: tiles per forward pass"}
            device: {type: string, description: "model: cpu, cuda, cuda:1 ... (default: cuda if available)"}
            command:
              type: string
              description: "external: shell command with {input} and {output} placeholders"
      preview:
        type: boolean
        default: true
        description: also write an H.264 preview of every enhanced video
      stills:
        type: integer
        minimum: 0
        default: 3
        description: PNG stills per enhanced video
  metrics: {type: object}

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

required: [recordings]
