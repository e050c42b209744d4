"""Rule train: train one residual model on the training split."""

from kaguyadem.runner import run
from kaguyadem.stages.learn import train_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        method=sm.wildcards.learned,
        index=sm.input.index,
        stats=sm.input.stats,
        model=sm.output.model,
        weights=sm.output.weights,
        log_csv=sm.output.log_csv,
        loss=sm.output.loss,
        train_config=sm.params.train,
        threads=sm.threads,
    )
