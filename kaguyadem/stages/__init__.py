"""Workflow stages: one module per rule file, one function per rule.

Each stage function reads its input files, calls the library and writes its output files
(atomically); it takes every input and output path explicitly. Rule ``X`` runs
``workflow/scripts/<X>.py``, which calls ``kaguyadem.stages.<file>.X_stage`` through
:func:`kaguyadem.runner.run`; the CLI calls the same functions, so every stage runs and is
tested without Snakemake.

=====================  ==========================  =========================================
rule file              module                      stage functions
=====================  ==========================  =========================================
``synth.smk``          :mod:`.synth`               ``synthesize_stage``
``select.smk``         :mod:`.select`              ``select_pairs_stage``
``compress.smk``       :mod:`.compress`            ``compress_stage`` (``compress_product``)
``disparity.smk``      :mod:`.disparity`           ``disparity_stage``, ``shift_experiment_stage``
``dequant.smk``        :mod:`.dequant`             ``dequant_prior_stage``, ``dequant_stage``,
                                                   ``dequant_gain_stage``
``tiles.smk``          :mod:`.tiles`               ``tile_stage``, ``tile_index_stage``
``learn.smk``          :mod:`.learn`               ``train_stage``, ``infer_stage``, ``evaluate_stage``
``dem.smk``            :mod:`.dem`                 ``infer_scene_stage``, ``dem_stage``,
                                                   ``dem_compare_stage``, ``dem_summary_stage``
``maps.smk``           :mod:`.maps`                ``dem_map_stage``, ``apply_map_stage``
                                                   (``map_dem``, ``align_stage``)
``uncertainty.smk``    :mod:`.uncertainty`         ``uncertainty_fit_stage``,
                                                   ``dem_uncertainty_stage``,
                                                   ``uncertainty_summary_stage``
``apply.smk``          :mod:`.apply`               ``apply_stage``, ``pair_products_stage``,
                                                   ``apply_summary_stage``, ``dequantize_stage``
``report.smk``         :mod:`.report`              ``report_stage``, ``disparity_sheet_stage``
=====================  ==========================  =========================================

The script imports the module of its rule file (``from kaguyadem.stages.dem import
dem_stage``); this ``__init__`` imports nothing, so a job loads only its own stage.

Layer 6. May import: every package below it. The stage modules do not import each other;
what several of them share is in :mod:`._io`.
"""
