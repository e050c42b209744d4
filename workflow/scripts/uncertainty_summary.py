"""Rule uncertainty_summary: the test pairs' uncertainty coverage in one table."""

from kaguyadem.runner import run
from kaguyadem.stages.uncertainty import uncertainty_summary_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(main, sm, coverage=list(sm.input.coverage), out=sm.output.coverage)
