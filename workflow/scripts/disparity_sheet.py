"""Rule disparity_sheet: one report image per pair, every table's disparity minus the uncompressed."""

from kaguyadem.runner import run
from kaguyadem.stages.report import disparity_sheet_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        disparities=list(sm.input.disparities),
        variants=list(sm.params.variants),
        sheet=sm.output.sheet,
        title=sm.wildcards.pair,
    )
