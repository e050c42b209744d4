"""Rule dequant: dequantize a compressed pair with its table's prior and rematch it."""

from kaguyadem.runner import run
from kaguyadem.stages.dequant import dequant_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        tc1=sm.input.tc1,
        tc2=sm.input.tc2,
        prior=sm.input.prior,
        disparity=sm.output.disparity,
        disparity_mean=sm.output.disparity_mean,
        disparity_cross=sm.output.disparity_cross,
        quality=sm.output.quality,
        info=sm.output.info,
        tc1_dq=sm.output.tc1_dq,
        tc2_dq=sm.output.tc2_dq,
        stereo={**sm.params.stereo, "threads": sm.threads},
        table_file=sm.params.table_file,
        n_samples=sm.params.n_samples,
        noise=sm.params.noise,
        seed=sm.params.seed,
        dn_per_count=sm.params.dn_per_count,
        cross_view=sm.params.cross_view,
        chain=sm.params.chain,
        calibration=sm.params.calibration,
        calibration_dir=sm.params.calibration_dir,
    )
