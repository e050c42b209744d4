"""Rule dem: a DEM GeoTIFF from a disparity map (optionally corrected by a residual)."""

from kaguyadem.runner import run
from kaguyadem.stages.dem import dem_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        tc1=sm.input.tc1,
        disparity=sm.input.disparity,
        residual=sm.input.get("residual"),
        pair=sm.params.pair,
        dem=sm.output.dem,
    )
