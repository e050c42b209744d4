# kaguya-dem: remove onboard DCT-compression noise from Kaguya TC stereo disparity and DEMs.
#
#   snakemake -n                    # inspect the DAG
#   snakemake --cores all           # the whole workflow (default: synthetic scenes)
#   snakemake tile_all --cores all  # up to a stage (see README, "Stage targets")

from snakemake.utils import min_version

min_version("9.0")


configfile: "config/config.yaml"


include: "workflow/rules/common.smk"
include: "workflow/rules/synth.smk"
include: "workflow/rules/select.smk"
include: "workflow/rules/compress.smk"
include: "workflow/rules/disparity.smk"
include: "workflow/rules/tiles.smk"
include: "workflow/rules/learn.smk"
include: "workflow/rules/dem.smk"
include: "workflow/rules/report.smk"


rule all:
    input:
        rules.report.output,
    default_target: True
