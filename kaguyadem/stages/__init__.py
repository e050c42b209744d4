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
``tiles.smk``          :mod:`.tiles`               ``tile_stage``, ``tile_index_stage``
``learn.smk``          :mod:`.learn`               ``train_stage``, ``infer_stage``, ``evaluate_stage``
``dem.smk``            :mod:`.dem`                 ``infer_scene_stage``, ``dem_stage``,
                                                   ``dem_compare_stage``, ``dem_summary_stage``,
                                                   ``apply_stage``
``report.smk``         :mod:`.report`              ``report_stage``
=====================  ==========================  =========================================

The names are re-exported here for callers that do not care which room a stage is in.
"""

from __future__ import annotations

from .compress import compress_product, compress_stage
from .dem import apply_stage, dem_compare_stage, dem_stage, dem_summary_stage, infer_scene_stage
from .disparity import disparity_stage, shift_experiment_stage
from .learn import evaluate_stage, infer_stage, train_stage
from .report import report_stage
from .select import select_pairs_stage
from .synth import synthesize_stage
from .tiles import tile_index_stage, tile_stage

__all__ = [
    "apply_stage",
    "compress_product",
    "compress_stage",
    "dem_compare_stage",
    "dem_stage",
    "dem_summary_stage",
    "disparity_stage",
    "evaluate_stage",
    "infer_scene_stage",
    "infer_stage",
    "report_stage",
    "select_pairs_stage",
    "shift_experiment_stage",
    "synthesize_stage",
    "tile_index_stage",
    "tile_stage",
    "train_stage",
]
