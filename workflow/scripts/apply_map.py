"""Rule apply_map: the apply DEM map-projected (point2dem) and, with a reference DEM,
aligned to it (pc_align + geodiff)."""

from kaguyadem.runner import run
from kaguyadem.stages.maps import apply_map_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        image_dem=sm.input.dem,
        tc1=sm.input.tc1,
        dem=sm.output.dem,
        reference=sm.input.get("reference"),
        aligned=sm.output.get("aligned"),
        diff=sm.output.get("diff"),
        align=sm.output.get("align"),
        sigma_px=sm.input.get("sigma_px"),
        info=sm.input.get("info"),
        uncertainty_model=sm.input.get("uncertainty_model"),
        sigma=sm.output.get("sigma"),
        sigma_map=sm.output.get("sigma_map"),
        projection=sm.params.projection,
        posting_m=sm.params.posting_m,
    )
