"""Rule dem_compare: DEM quality of compressed and corrected DEMs against the references."""

from kaguyadem.runner import run
from kaguyadem.stages.dem import dem_compare_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        reference=sm.input.reference,
        compressed=sm.input.compressed,
        tc1=sm.input.tc1,
        corrected={m: sm.input[f"dem_{m}"] for m in sm.params.methods},
        truth_dem=sm.input.get("truth_dem"),
        pair=sm.wildcards.pair,
        table=sm.wildcards.table,
        metrics=sm.output.metrics,
        hillshade=sm.output.hillshade,
        hillshade_tif=sm.output.hillshade_tif,
        errors=sm.output.errors,
    )
