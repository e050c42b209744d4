"""Rule dem_alignment_summary: the test pairs' alignment checks in one table."""

from kaguyadem.runner import run
from kaguyadem.stages.maps import table_concat_stage as main

if "snakemake" in globals():
    sm = globals()["snakemake"]
    run(main, sm, tables=list(sm.input.tables), out=sm.output.table)
