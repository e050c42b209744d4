"""Checkpoint pair_products: pair the compressed TC1/TC2 products of apply.folder."""

from kaguyadem.runner import run
from kaguyadem.stages.apply import pair_products_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        folder=sm.params.folder,
        pairs=sm.output.pairs,
        rejected=sm.output.rejected,
        limits=sm.params.limits,
    )
