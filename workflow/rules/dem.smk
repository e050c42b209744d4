# Stage 6: full-scene residuals, DEMs and their quality.


rule infer_scene:
    input:
        unpack(infer_scene_inputs),
    output:
        residual="results/predictions/{method}/scenes/{pair}/{table}.tif",
    params:
        infer=lambda wc: infer_options(wc.method, scene=True),
        table_file=config["compression"]["table_file"],
    log:
        rule_log("infer_scene", "method", "pair", "table"),
    benchmark:
        rule_benchmark("infer_scene", "method", "pair", "table")
    threads: 2
    resources:
        mem_mb=6000,
        runtime=30,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/infer_scene.py"


rule dem:
    input:
        unpack(dem_inputs),
    output:
        dem="results/dem/{pair}/{variant}/{source}.tif",
    params:
        pair=lambda wc: pair_row(wc.pair).to_dict(),
    log:
        rule_log("dem", "pair", "variant", "source"),
    benchmark:
        rule_benchmark("dem", "pair", "variant", "source")
    threads: 1
    resources:
        mem_mb=3000,
        runtime=10,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/dem.py"


rule dem_compare:
    input:
        unpack(dem_compare_inputs),
    output:
        metrics="results/dem/{pair}/{table}/metrics.csv",
        hillshade=report(
            "results/dem/{pair}/{table}/hillshade.png",
            caption="../report/dem_hillshade.rst",
            category="7. DEMs",
            labels={"pair": "{pair}", "table": "{table}", "figure": "hillshade"},
        ),
        errors=report(
            "results/dem/{pair}/{table}/errors.png",
            caption="../report/dem_errors.rst",
            category="7. DEMs",
            labels={"pair": "{pair}", "table": "{table}", "figure": "errors"},
        ),
        hillshade_tif="results/dem/{pair}/{table}/hillshade.tif",
    params:
        methods=DEM_METHODS,
    log:
        rule_log("dem_compare", "pair", "table"),
    benchmark:
        rule_benchmark("dem_compare", "pair", "table")
    threads: 1
    resources:
        mem_mb=3000,
        runtime=10,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/dem_compare.py"


rule dem_summary:
    input:
        metrics=all_dem_metrics,
    output:
        metrics=report(
            "results/dem/metrics.csv",
            caption="../report/dem_metrics.rst",
            category="7. DEMs",
        ),
    log:
        rule_log("dem_summary"),
    benchmark:
        rule_benchmark("dem_summary")
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/dem_summary.py"


rule dem_all:
    input:
        stage_dem,
