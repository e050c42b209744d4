"""Rule dem_summary: gather the DEM metrics of all test pairs into one table."""

from kaguyadem.runner import run
from kaguyadem.stages.dem import dem_summary_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        metrics=list(sm.input.metrics),
        out=sm.output.metrics,
    )
