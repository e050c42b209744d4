"""Rule select_pairs: scan the catalog, pair TC1/TC2 products, write pairs.csv/rejected.csv."""

from kaguyadem.runner import run
from kaguyadem.stages.select import select_pairs_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        folder=sm.params.folder,
        pairs_csv=sm.output.pairs,
        rejected_csv=sm.output.rejected,
        limits=sm.params.limits,
        pinned=sm.params.limits.get("pinned"),
    )
