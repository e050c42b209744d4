"""Rule dem_uncertainty: the 1-sigma height raster of every DEM of a test pair."""

from kaguyadem.runner import run
from kaguyadem.stages.uncertainty import dem_uncertainty_stage as main


def _group(named, prefix):
    return {k[len(prefix) :]: v for k, v in named.items() if k.startswith(prefix)}


if "snakemake" in globals():
    sm = globals()["snakemake"]
    inputs = dict(sm.input.items())
    run(
        main,
        sm,
        model=sm.input.model,
        tc1=sm.input.tc1,
        dems=_group(inputs, "dem__"),
        sigma=_group(inputs, "sigma__"),
        tc1_compressed=_group(inputs, "tc1c__"),
        out={k: v for k, v in sm.output.items() if k != "coverage"},
        coverage=sm.output.coverage,
        pair=sm.wildcards.pair,
        truth_dem=sm.input.get("truth_dem"),
        table_file=sm.params.table_file,
    )
