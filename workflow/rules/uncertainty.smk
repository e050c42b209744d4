# Stage 6c: the DEMs' 1-sigma height uncertainty (m), calibrated on the training pairs'
# truth and checked on the test pairs' (kaguyadem.dem.uncertainty; docs/maps.md).


rule uncertainty_fit:
    input:
        unpack(uncertainty_fit_inputs),
    output:
        model="results/dem/uncertainty/model.json",
    params:
        training=uncertainty_training,
        table_file=config["compression"]["table_file"],
    log:
        rule_log("uncertainty_fit"),
    benchmark:
        rule_benchmark("uncertainty_fit")
    threads: 1
    resources:
        mem_mb=4000,
        runtime=20,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/uncertainty_fit.py"


rule dem_uncertainty:
    input:
        unpack(dem_uncertainty_inputs),
    output:
        **{f"{v}__{s}": f"results/dem/{{pair}}/{v}/{s}_sigma.tif" for v, s in DEM_MAP_NAMES},
        coverage="results/dem/{pair}/uncertainty.csv",
    params:
        table_file=config["compression"]["table_file"],
    log:
        rule_log("dem_uncertainty", "pair"),
    benchmark:
        rule_benchmark("dem_uncertainty", "pair")
    threads: 1
    resources:
        mem_mb=3000,
        runtime=10,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/dem_uncertainty.py"


rule uncertainty_summary:
    input:
        coverage=lambda wc: [f"results/dem/{p}/uncertainty.csv" for p in test_pair_ids()],
    output:
        coverage=report(
            "results/dem/uncertainty.csv",
            caption="../report/dem_uncertainty.rst",
            category="7. DEMs",
        ),
    log:
        rule_log("uncertainty_summary"),
    benchmark:
        rule_benchmark("uncertainty_summary")
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/uncertainty_summary.py"
