"""Rule dem_reference: a test pair's SLDEM-like reference from its truth, every map DEM
aligned to it, the recovered shift and the aligned DEMs' error against the truth."""

from kaguyadem.runner import run
from kaguyadem.stages.maps import demo_align_stage as main


def _group(named, prefix):
    return {k[len(prefix) :]: v for k, v in named.items() if k.startswith(prefix)}


if "snakemake" in globals():
    sm = globals()["snakemake"]
    out = dict(sm.output.items())
    demo = dict(sm.params.demo)
    run(
        main,
        sm,
        truth_dem=sm.input.truth_dem,
        tc1=sm.input.tc1,
        dems=_group(dict(sm.input.items()), "dem__"),
        reference=sm.output.reference,
        aligned=_group(out, "aligned__"),
        diff=_group(out, "diff__"),
        align=_group(out, "align__"),
        table=sm.output.table,
        hillshade=sm.output.hillshade,
        pair=sm.wildcards.pair,
        shift_m=tuple(demo["shift_m"]),
        tilt=tuple(demo["tilt"]),
        reference_posting_m=demo["posting_m"],
        noise_m=demo["noise_m"],
        seed=demo["seed"],
        projection=sm.params.projection,
        posting_m=sm.params.posting_m,
    )
