"""Rule compress: compress both images of a pair with one quantization table."""

from kaguyadem.runner import run
from kaguyadem.stages.compress import compress_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        tc1=sm.input.tc1,
        tc2=sm.input.tc2,
        table=sm.wildcards.table,
        out_tc1=sm.output.tc1,
        out_tc2=sm.output.tc2,
        table_file=sm.params.table_file,
        dn_per_count=sm.params.dn_per_count,
        chain=sm.params.chain,
        calibration_dir=sm.params.calibration_dir,
    )
