"""Rule dem_map: every TC1-geometry DEM of a pair, map-projected (point2dem)."""

from kaguyadem.runner import run
from kaguyadem.stages.maps import dem_map_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    names = [k for k in sm.output.keys() if not k.startswith("sigma__")]
    sigmas = [k for k in sm.output.keys() if k.startswith("sigma__")]
    run(
        main,
        sm,
        dems={k: sm.input[k] for k in names},
        tc1=sm.input.tc1,
        out={k: sm.output[k] for k in names},
        sigma={k[len("sigma__") :]: sm.input[k] for k in sigmas},
        sigma_out={k[len("sigma__") :]: sm.output[k] for k in sigmas},
        projection=sm.params.projection,
        posting_m=sm.params.posting_m,
    )
