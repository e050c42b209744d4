"""Rule apply_summary: one table of every corrected pair and every rejected product."""

from kaguyadem.runner import run
from kaguyadem.stages.apply import apply_summary_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        infos=list(sm.input.infos),
        aligns=list(sm.input.aligns),
        pairs=sm.input.pairs,
        rejected=sm.input.rejected,
        out=sm.output.summary,
        markdown=sm.output.markdown,
    )
