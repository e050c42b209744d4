$schema: "https://json-schema.org/draft/2020-12/schema"
description: kaguya-dem workflow configuration
type: object
additionalProperties: false
definitions:
  train_method:
    type: object
    properties:
      epochs: {type: integer, minimum: 1}
      batch: {type: integer, minimum: 1}
      lr: {type: number, exclusiveMinimum: 0}
      crop: {type: integer, minimum: 16, multipleOf: 8}
      time_budget_min: {type: [number, "null"], exclusiveMinimum: 0}
      keep_best: {type: boolean}
      keep_best_min_gain: {type: number, minimum: 0}
      model: {type: object}
    additionalProperties: true
properties:
  catalog:
    type: object
    additionalProperties: false
    properties:
      source: {type: string, enum: [synthetic, folder], default: synthetic}
      folder: {type: [string, "null"], default: null}
      # real lunar images (PNG, TIFF, ISIS3 cube, PDS3; bundled:<name> for the package's):
      # each gives synthetic.texture_pairs texture scenes (kaguyadem.scene.texture)
      textures:
        type: array
        items: {type: string, minLength: 1}
        default: []
    default: {}
  synthetic:
    type: object
    additionalProperties: false
    properties:
      n_pairs: {type: integer, minimum: 1, default: 8}
      shape:
        type: array
        items: {type: integer, minimum: 64}
        minItems: 2
        maxItems: 2
        default: [384, 384]
      seed: {type: integer, default: 2025}
      scene: {type: object, default: {}}
      # catalog indices of the low-orbit scenes (~50 km: 5 m samples, 10 m lines)
      low_orbit_scenes:
        type: array
        items: {type: integer, minimum: 0}
        default: []
      # texture scenes per catalog.textures entry, and texture px per TC sample
      texture_pairs: {type: integer, minimum: 1, default: 1}
      texture_oversample: {type: number, minimum: 0.25, maximum: 16, default: 2.0}
    default: {}
  pairs:
    type: object
    additionalProperties: false
    properties:
      max_pairs: {type: integer, minimum: 1, default: 70}
      min_overlap: {type: number, minimum: 0, maximum: 1, default: 0.5}
      max_incidence_diff_deg: {type: number, minimum: 0, default: 10.0}
      max_azimuth_diff_deg: {type: number, minimum: 0, default: 20.0}
      latitude_range:
        type: array
        items: {type: number, minimum: -90, maximum: 90}
        minItems: 2
        maxItems: 2
        default: [-70.0, 70.0]
      pinned: {type: [string, "null"], default: null}
    default: {}
  compression:
    type: object
    additionalProperties: false
    properties:
      tables:
        oneOf:
          - {type: string, enum: [all]}
          - {type: array, items: {type: string, pattern: "^[A-Za-z0-9_]+$"}, minItems: 1}
        default: all
      table_file: {type: [string, "null"], default: null}
      chain: {type: string, enum: [onboard, paper], default: onboard}
      calibration_dir: {type: [string, "null"], default: null}
      dn_per_count: {type: [number, "null"], exclusiveMinimum: 0, default: null}
    default: {}
  stereo:
    type: object
    default: {}
  shift_experiment:
    type: object
    additionalProperties: false
    properties:
      shift: {type: integer, minimum: 1, default: 97}
      fractional_shift: {type: [number, "null"], default: 97.3}
      scales: {type: array, items: {type: number, exclusiveMinimum: 0}, minItems: 1, default: [1.0, 0.75, 0.5, 0.25, 0.1, 0.05]}
      table: {type: string, default: SF008S_A}
      max_scenes: {type: integer, minimum: 1, default: 3}
    default: {}
  tiles:
    type: object
    additionalProperties: false
    properties:
      size: {type: integer, minimum: 32, multipleOf: 8, default: 256}
      stride: {type: integer, minimum: 8, multipleOf: 8, default: 128}
      min_valid_fraction: {type: number, minimum: 0, maximum: 1, default: 0.4}
    default: {}
  split:
    type: object
    additionalProperties: false
    properties:
      by: {type: string, enum: [pair, tile], default: pair}
      test_fraction: {type: number, exclusiveMinimum: 0, exclusiveMaximum: 1, default: 0.1}
      min_test_pairs: {type: integer, minimum: 1, default: 2}
      seed: {type: integer, default: 0}
      holdout_tables: {type: array, items: {type: string}, default: []}
      val_pairs: {type: integer, minimum: 0, default: 0}
      # texture scenes are split by source: these sources are the test ones ([]: drawn);
      # each must be a source of catalog.textures (cleared when catalog.textures is empty)
      texture_test_sources: {type: array, items: {type: string}, default: []}
      # ... and these validate (the trainer's held-out pairs of real-image structure)
      texture_val_sources: {type: array, items: {type: string}, default: []}
    default: {}
  methods:
    type: array
    items: {type: string, enum: [none, lpf, dequant, unet, unet_tablecond, diffusion, stereonet]}
    minItems: 1
    uniqueItems: true
    default: [none, lpf, unet, unet_tablecond, diffusion, stereonet]
  train:
    type: object
    additionalProperties: false
    properties:
      device: {type: string, enum: [auto, cpu, cuda], default: auto}
      unet: {$ref: "#/definitions/train_method"}
      unet_tablecond: {$ref: "#/definitions/train_method"}
      diffusion: {$ref: "#/definitions/train_method"}
      stereonet: {$ref: "#/definitions/train_method"}
    default: {}
  infer:
    type: object
    properties:
      max_tiles: {type: [integer, "null"], minimum: 1, default: null}
      batch: {type: integer, minimum: 1, default: 8}
    additionalProperties: {type: object}
    default: {}
  dequant:
    type: object
    additionalProperties: false
    properties:
      prior: {type: string, enum: [fitted, laplace], default: fitted}
      n_activity_classes: {type: integer, minimum: 1, maximum: 16, default: 4}
      max_prior_pairs: {type: integer, minimum: 1, default: 8}
      n_samples: {type: integer, minimum: 0, default: 0}
      seed: {type: integer, default: 0}
      modulate: {type: boolean, default: true}
      calibration: {type: string, enum: [estimated, files], default: estimated}
      cross_view:
        type: object
        additionalProperties: false
        properties:
          enabled: {type: boolean, default: true}
          tau_scale: {type: number, exclusiveMinimum: 0, default: 0.5}
          iterations: {type: integer, minimum: 1, default: 2}
        default: {}
      noise:
        type: [object, "null"]
        additionalProperties: false
        required: [dn_per_count, gain_e_per_count, read_noise_e]
        properties:
          dn_per_count: {type: number, exclusiveMinimum: 0}
          gain_e_per_count: {type: number, exclusiveMinimum: 0}
          read_noise_e: {type: number, minimum: 0}
        default: null
    default: {}
  dem:
    type: object
    additionalProperties: false
    properties:
      tables: {type: array, items: {type: string}, default: [SF008S_A]}
      methods: {type: array, items: {type: string, enum: [none, lpf, dequant, unet, unet_tablecond, diffusion, stereonet]}, default: [lpf, unet]}
      projection: {type: string, default: auto}
      posting_m: {type: number, exclusiveMinimum: 0, default: 10.0}
      reference: {type: ["string", "null"], default: null}
      uncertainty_model: {type: ["string", "null"], default: null}
      # the demo's check of the alignment (rule dem_reference): an SLDEM2015-like reference
      # from each test pair's truth; null: none
      demo_reference:
        type: ["object", "null"]
        additionalProperties: false
        properties:
          posting_m: {type: number, exclusiveMinimum: 0, default: 59.0}
          noise_m: {type: number, minimum: 0, default: 3.0}
          shift_m: {type: array, items: {type: number}, minItems: 3, maxItems: 3, default: [30.0, -20.0, 100.0]}
          tilt: {type: array, items: {type: number}, minItems: 2, maxItems: 2, default: [2.0e-5, -1.0e-5]}
          seed: {type: integer, default: 0}
        default: {}
    default: {}
  apply:
    type: object
    additionalProperties: false
    properties:
      model: {type: string, default: dequant}
      force: {type: boolean, default: false}
      estimate_table: {type: boolean, default: true}
      source: {type: string, enum: [pairs, folder], default: pairs}
      folder: {type: ["string", "null"], default: null}
      weights: {type: ["string", "null"], default: null}
      prior: {type: ["string", "null"], default: null}
      model_dir: {type: ["string", "null"], default: null}
      float: {type: boolean, default: false}
      cross_view: {type: boolean, default: false}
      pairs:
        type: array
        items:
          type: object
          required: [name, tc1, tc2]
          additionalProperties: false
          properties:
            name: {type: string, pattern: "^[A-Za-z0-9_\\-]+$"}
            tc1: {type: string}
            tc2: {type: string}
        default: []
    default: {}
