# Stage 7: the headline numbers (results/summary.md); `snakemake --report` builds the HTML.
#
# The HTML report (`make demo` writes results/report.html) embeds every file flagged with
# report(). To keep it small enough for a browser (<= 20 MB), the disparity maps enter it
# as one JPEG sheet per pair (rule disparity_sheet), not as one preview per map.


report: "../report/workflow.rst"


rule disparity_sheet:
    input:
        disparities=lambda wc: [disparity_file(wc.pair, v) for v in ["uncompressed", *TABLES]],
    output:
        sheet=report(
            "results/report/disparity/{pair}.jpg",
            caption="../report/disparity_sheet.rst",
            category="3. Disparity",
            labels={"pair": "{pair}", "figure": "disparity sheet"},
        ),
    params:
        variants=["uncompressed", *TABLES],
    log:
        rule_log("disparity_sheet", "pair"),
    benchmark:
        rule_benchmark("disparity_sheet", "pair")
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/disparity_sheet.py"


rule report:
    input:
        pairs="results/pairs.csv",
        shift="results/shift_experiment.csv",
        counts="results/tiles/counts.csv",
        stats="results/tiles/stats.json",
        overall="results/metrics/overall.csv",
        per_pair="results/metrics/per_pair.csv",
        dem="results/dem/metrics.csv",
        uncertainty="results/dem/uncertainty.csv",
        alignment=lambda wc: (
            ["results/dem_map/alignment.csv"] if demo_reference_pairs() else []
        ),
        apply=all_apply,
        models=all_models,
        gains=all_dequant_gains,
        sheets=lambda wc: expand("results/report/disparity/{pair}.jpg", pair=pair_ids()),
    output:
        summary=report(
            "results/summary.md",
            caption="../report/summary.rst",
            category="0. Summary",
        ),
    log:
        rule_log("report"),
    benchmark:
        rule_benchmark("report")
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/report.py"
