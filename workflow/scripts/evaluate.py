"""Rule evaluate: metrics and figures of every method on the test split (Tables III-IV)."""

from kaguyadem.runner import run
from kaguyadem.stages.learn import evaluate_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        index=sm.input.index,
        stats=sm.input.stats,
        predictions=list(sm.input.predictions),
        pairs=sm.input.pairs,
        methods=list(sm.params.methods),
        per_pair=sm.output.per_pair,
        overall=sm.output.overall,
        overall_clean=sm.output.overall_clean,
        markdown=sm.output.markdown,
        residual_maps=sm.output.residual_maps,
        hist2d=sm.output.hist2d,
        max_tiles=sm.params.max_tiles,
    )
