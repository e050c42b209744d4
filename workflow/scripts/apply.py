"""Rule apply_pair: correct a compressed TC pair with a trained model; write disparity, DEM,
hillshade and info."""

from kaguyadem.runner import run
from kaguyadem.stages.apply import apply_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        tc1=sm.input.tc1,
        tc2=sm.input.tc2,
        method=sm.params.method,
        model_dir=sm.params.model_dir,
        prior=sm.input.get("prior"),
        dequant_gain=sm.input.get("dequant_gain"),
        disparity=sm.output.disparity,
        dem=sm.output.dem,
        hillshade=sm.output.hillshade,
        hillshade_tif=sm.output.hillshade_tif,
        info=sm.output.info,
        sigma=sm.output.sigma,
        force=sm.params.force,
        estimate_table=sm.params.estimate_table,
        stereo={**sm.params.stereo, "threads": sm.threads},
        table_file=sm.params.table_file,
        infer_config=sm.params.infer,
        chain=sm.params.chain,
        calibration_dir=sm.params.calibration_dir,
    )
