# Stage 7: the headline numbers (results/summary.md); `snakemake --report` builds the HTML.


rule report:
    input:
        pairs="results/pairs.csv",
        shift="results/shift_experiment.csv",
        counts="results/tiles/counts.csv",
        stats="results/tiles/stats.json",
        overall="results/metrics/overall.csv",
        per_pair="results/metrics/per_pair.csv",
        dem="results/dem/metrics.csv",
        apply=all_apply,
        models=all_models,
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
