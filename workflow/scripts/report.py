"""Rule report: the headline numbers of the run (results/summary.md)."""

from kaguyadem.runner import run
from kaguyadem.stages.report import report_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(
        main,
        sm,
        results_dir="results",
        summary=sm.output.summary,
    )
