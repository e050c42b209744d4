"""Rule infer_scene: full-scene residual of a compressed test pair (blended tiles)."""

from kaguyadem.runner import run
from kaguyadem.stages.dem import infer_scene_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        method=sm.wildcards.method,
        tc1=sm.input.tc1,
        tc2=sm.input.tc2,
        disparity=sm.input.disparity,
        stats=sm.input.stats,
        model=sm.input.model[0] if sm.input.model else None,
        residual=sm.output.residual,
        infer_config=sm.params.infer,
        table_file=sm.params.table_file,
        quality=sm.input.get("quality"),
        sigma_px=sm.input.get("sigma_px"),
        disp_dq=sm.input.get("disp_dq"),
        tc1_dq=sm.input.get("tc1_dq"),
        tc2_dq=sm.input.get("tc2_dq"),
        dequant_gain=sm.input.get("dequant_gain"),
        disp_dq_mean=sm.input.get("disp_dq_mean"),
        disp_dq_cross=sm.input.get("disp_dq_cross"),
    )
