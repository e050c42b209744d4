"""Rule apply_footprints: footprints.geojson, a lon/lat polygon per corrected pair."""

from kaguyadem.runner import run
from kaguyadem.stages.maps import footprints_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        summary=sm.input.summary,
        pairs=sm.input.pairs,
        infos=list(sm.input.infos),
        aligns=list(sm.input.aligns),
        out=sm.output.footprints,
    )
