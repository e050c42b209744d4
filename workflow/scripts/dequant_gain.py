"""Rule dequant_gain: the per-table weights of the dequant predictors on the training pairs."""

from kaguyadem.runner import run
from kaguyadem.stages.dequant import dequant_gain_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        disp_c=list(sm.input.disp_c),
        disp_dq=list(sm.input.disp_dq),
        disp_dq_mean=list(sm.input.disp_dq_mean),
        disp_dq_cross=list(sm.input.disp_dq_cross),
        disp_u=list(sm.input.disp_u),
        tc1_c=list(sm.input.tc1_c),
        modulate=bool(sm.params.modulate),
        table=sm.wildcards.table,
        gain=sm.output.gain,
        figure=sm.output.figure,
        dequant=dict(sm.params.dequant),
        stereo=sm.params.stereo,
    )
