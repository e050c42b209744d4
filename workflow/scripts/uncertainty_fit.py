"""Rule uncertainty_fit: the height-uncertainty calibration, fitted on the training pairs."""

from kaguyadem.runner import run
from kaguyadem.stages.uncertainty import uncertainty_fit_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        training=sm.params.training,
        out=sm.output.model,
        table_file=sm.params.table_file,
    )
