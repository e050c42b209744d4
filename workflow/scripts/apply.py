"""Rule apply: correct a compressed TC pair with a trained model; write disparity, DEM, hillshade."""

import os

from kaguyadem.runner import run
from kaguyadem.stages import apply_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        tc1=sm.input.tc1,
        tc2=sm.input.tc2,
        model_dir=sm.params.model_dir,
        out_dir=os.path.dirname(sm.output.dem),
        force=sm.params.force,
        stereo=sm.params.stereo,
        table_file=sm.params.table_file,
    )
