"""Rule dequantize_pair: the dequantized PDS3 products of one compressed pair of apply.folder."""

from kaguyadem.runner import run
from kaguyadem.stages.apply import dequantize_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        tc1=sm.input.tc1,
        tc2=sm.input.tc2,
        out_dir=sm.output.products,
        info=sm.output.info,
        prior=sm.params.prior,
        float32=sm.params.float32,
        stereo={**sm.params.stereo, "threads": sm.threads},
        table_file=sm.params.table_file,
        estimate_table=sm.params.estimate_table,
        cross_view=sm.params.cross_view,
    )
