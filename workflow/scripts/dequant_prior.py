"""Rule dequant_prior: the dequantization prior of one table (JSON)."""

from kaguyadem.runner import run
from kaguyadem.stages.dequant import dequant_prior_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        images=list(sm.input.images),
        table=sm.wildcards.table,
        prior=sm.output.prior,
        kind=sm.params.kind,
        n_activity_classes=sm.params.n_activity_classes,
        table_file=sm.params.table_file,
        dn_per_count=sm.params.dn_per_count,
        chain=sm.params.chain,
        calibration_dir=sm.params.calibration_dir,
    )
