"""Learned corrections: the tile dataset, the residual models, training and inference.

Modules and their public names:

- :mod:`.tiles`: compressed TC2 rectified into TC1 geometry, 256x256 tiles with residual
  targets, the split and the index (``rectify``, ``make_tiles``, ``build_index``,
  ``test_pairs``, ``read_shard``).
- :mod:`.models`: the residual models (``build_model``, ``model_class``; U-Nets, the
  diffusion and stereo-refiner baselines, LPF) and their input planes.
- :mod:`.train`: training within a step or time budget (``train``), with
  :mod:`.train_loop` (the epochs), :mod:`.train_state` (the loop's state),
  :mod:`.train_val` (validation and the best weights) and :mod:`.train_io` (checkpoints,
  model files, the log).
- :mod:`.infer`: predictions for test tiles and whole scenes (``predict_tiles``,
  ``predict_scene_residual``).

This package's init module imports nothing, so :mod:`.tiles` loads without torch.

Layer 4. May import: the foundation modules, :mod:`kaguyadem.io`,
:mod:`kaguyadem.compression`, :mod:`kaguyadem.stereo`; numpy, torch, pandas, safetensors.
"""
