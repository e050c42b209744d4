"""Rule train: train one residual model on the training split."""

from kaguyadem.runner import run
from kaguyadem.stages import train_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        method=sm.wildcards.learned,
        index=sm.input.index,
        stats=sm.input.stats,
        out_dir=sm.params.out_dir,
        train_config=sm.params.train,
        threads=sm.threads,
    )
