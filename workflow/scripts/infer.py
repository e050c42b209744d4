"""Rule infer: predict the residual of every test tile with one method."""

from kaguyadem.runner import run
from kaguyadem.stages.learn import infer_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        method=sm.wildcards.method,
        index=sm.input.index,
        stats=sm.input.stats,
        model=sm.input.model[0] if sm.input.model else None,
        predictions=sm.output.predictions,
        infer_config=sm.params.infer,
    )
