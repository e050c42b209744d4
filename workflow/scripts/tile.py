"""Rule tile: rectified 256x256 tiles and residual targets of one (pair, table)."""

from kaguyadem.runner import run
from kaguyadem.stages.tiles import tile_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        tc1=sm.input.tc1,
        tc2=sm.input.tc2,
        disp_c=sm.input.disp_c,
        disp_u=sm.input.disp_u,
        quality=sm.input.get("quality"),
        sigma_px=sm.input.get("sigma_px"),
        disp_dq=sm.input.get("disp_dq"),
        tc1_dq=sm.input.get("tc1_dq"),
        tc2_dq=sm.input.get("tc2_dq"),
        dequant_gain=sm.input.get("dequant_gain"),
        disp_dq_mean=sm.input.get("disp_dq_mean"),
        disp_dq_cross=sm.input.get("disp_dq_cross"),
        truth_dem=sm.input.get("truth_dem"),
        truth_disparity=sm.input.get("truth_disparity"),
        shard=sm.output.shard,
        summary=sm.output.summary,
        size=sm.params.size,
        stride=sm.params.stride,
        min_valid_fraction=sm.params.min_valid_fraction,
        table_file=sm.params.table_file,
    )
