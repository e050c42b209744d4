# kaguya-dem: remove onboard DCT-compression noise from Kaguya TC stereo disparity and DEMs.
#
#   snakemake -n                    # inspect the DAG
#   snakemake --cores all           # the whole workflow (default: synthetic scenes)
#   snakemake tile_all --cores all  # up to a stage (see README, "Stage targets")

import os

from snakemake.utils import min_version

min_version("9.0")


# the defaults, from the workflow's own folder: also read under --directory (issue 42)
configfile: os.path.join(workflow.basedir, "config", "config.yaml")


include: "workflow/rules/common.smk"
include: "workflow/rules/synth.smk"
include: "workflow/rules/select.smk"
include: "workflow/rules/compress.smk"
include: "workflow/rules/disparity.smk"
include: "workflow/rules/dequant.smk"
include: "workflow/rules/tiles.smk"
include: "workflow/rules/learn.smk"
include: "workflow/rules/dem.smk"
include: "workflow/rules/maps.smk"
include: "workflow/rules/uncertainty.smk"
include: "workflow/rules/apply.smk"
include: "workflow/rules/report.smk"


rule all:
    input:
        rules.report.output,
        # every output of every stage, so a rerun completes a half-written job (common.smk)
        stage_synthesize,
        stage_select,
        stage_compress,
        stage_disparity,
        stage_dequant,
        stage_tile,
        stage_train,
        stage_infer,
        stage_evaluate,
        stage_dem,
        stage_apply,
    default_target: True
