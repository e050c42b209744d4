"""Rule disparity_sheet: one report image per pair, every table's disparity minus the uncompressed."""

from kaguyadem.plots import write_disparity_sheet as main
from kaguyadem.runner import run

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
