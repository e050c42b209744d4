# Issue 35: does a learned correction beat `dequant` on real lunar structure? Texture scenes
# (docs/texture.md) rendered from the bundled real images: trained on two Apollo 15 Metric
# frames, validated on a third, tested on the LROC NAC crop and the Kaguya TC thumbnail
# (other cameras, never seen), at config/reproduce.yaml's tile scale (512 x 512 scenes,
# 256 px tiles), each U-Net trained for 2,016 optimizer steps (63 an epoch, 32 epochs).
# docs/texture.md's tables were made with the command below before issue 42, when
# config/config.yaml was not read under --directory (Snakemake looked for the Snakefile's
# `configfile:` in the --directory and skipped it): the schema's defaults filled in what this
# file does not set. Since issue 42 the same command merges this file over config/config.yaml:
#
#   snakemake --configfile config/texture.yaml --cores all --directory runs/texture
#   .venv/bin/python benchmarks/texture_learning.py --results runs/texture/results --write-docs
#
# unet: the plain U-Net, learning the residual from the two images alone; unet_tablecond: the
# one round of model inputs the issue allows - the demo's physics planes (grid phases,
# gradients, matcher quality and sigma, the dequantized images), the `dequant` correction as
# its base (untrained, it is `dequant`) and the table's 64 quantization steps. A round of
# size (twice the channels, ~4x the arithmetic a step) did not fit this session's CPU time.
catalog:
  source: synthetic
  textures:
    - bundled:apollo15_m0295
    - bundled:apollo15_m0296
    - bundled:apollo15_m0298
    - bundled:lroc_nac_m143947267l
    - bundled:kaguya_tc1_07495n102e3030
synthetic:
  n_pairs: 2               # two synthetic pairs: one trains, one tests (reported apart)
  shape: [512, 512]
  seed: 2025
  scene: {d0_px: 24.7}
  texture_pairs: 3         # three scenes per image: 15 texture pairs
  texture_oversample: 2.0
pairs:
  max_pairs: 20
compression:
  tables: [SF008S_A, DRV_S050]
shift_experiment:
  max_scenes: 1
tiles:
  size: 256
  stride: 128
  min_valid_fraction: 0.4
split:
  by: pair
  test_fraction: 0.25
  min_test_pairs: 1
  seed: 0
  holdout_tables: []
  val_pairs: 0
  texture_test_sources: [lroc_nac_m143947267l, kaguya_tc1_07495n102e3030]
  texture_val_sources: [apollo15_m0298]
# The dequant the run used: the schema's defaults plus 8 draws - a prior fitted per table on
# the training pairs (4 activity classes), no sensor-noise model in the zero bins, the cross
# view and the modulated blend (the demo uses the Laplacian prior and the sensor's noise).
dequant:
  prior: fitted
  n_activity_classes: 4
  max_prior_pairs: 8
  n_samples: 8
  seed: 0
  noise: null
  cross_view: {enabled: true, tau_scale: 0.5, iterations: 2}
  modulate: true
methods: [none, lpf, dequant, unet, unet_tablecond]
train:
  device: auto
  unet:
    epochs: 32             # 63 steps an epoch at batch 8: 2,016 optimizer steps
    batch: 8
    lr: 0.003
    warmup_steps: 50
    crop: 64
    crops_per_tile: 4
    max_val_tiles: 8
    time_budget_min: null  # a fixed number of steps, not of minutes
    # the plain U-Net: the images and their conditioning channels only, predicting the whole
    # residual from scratch (no physics planes, no dequant base: the schema's defaults)
    model: {channels: [24, 48, 96, 192], aux: [], base: null}
  unet_tablecond:
    epochs: 32             # 63 steps an epoch at batch 8: 2,016 optimizer steps
    batch: 8
    lr: 0.003
    warmup_steps: 50
    crop: 64
    crops_per_tile: 4
    max_val_tiles: 8
    time_budget_min: null  # a fixed number of steps, not of minutes
    model:
      channels: [16, 32, 64, 128]
      aux: [phase1_y, phase1_x, phase2_y, grad_y, diff, quality, sigma, tc1_dq, tc2r_dq, disp_dq]
      base: disp_dq
infer:
  max_tiles: null
dem:
  tables: [SF008S_A]
  methods: [dequant, unet, unet_tablecond]
apply:
  model: dequant
  pairs: []
