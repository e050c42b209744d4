# Stage 1: select uncompressed stereo pairs (a checkpoint: later stages depend on its table).


checkpoint select_pairs:
    input:
        catalog_inputs,
    output:
        pairs=report(
            "results/pairs.csv",
            caption="../report/pairs.rst",
            category="1. Pairs",
        ),
        rejected="results/rejected.csv",
    params:
        folder=(
            "results/synthetic"
            if config["catalog"]["source"] == "synthetic"
            else config["catalog"]["folder"]
        ),
        limits=config["pairs"],
    log:
        rule_log("select_pairs"),
    benchmark:
        rule_benchmark("select_pairs")
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/select_pairs.py"


rule select_all:
    input:
        stage_select,
