# Stage 7: correct real compressed products. `apply`: the pairs of config apply.pairs (or the
# demo's own first compressed test pair). `apply_all`: every compressed TC1/TC2 pair of a
# folder (apply.source: folder), one job per pair, then one summary table. `dequantize_all`:
# only the dequantized products of those pairs, for ISIS and the Ames Stereo Pipeline.


rule apply_pair:
    input:
        unpack(apply_inputs),
    output:
        disparity="results/apply/{name}/disparity_corrected.tif",
        dem="results/apply/{name}/dem.tif",
        hillshade=report(
            "results/apply/{name}/hillshade.png",
            caption="../report/apply.rst",
            category="8. Apply",
        ),
        hillshade_tif="results/apply/{name}/hillshade.tif",
        info="results/apply/{name}/info.json",
        sigma="results/apply/{name}/sigma.tif",
    params:
        method=config["apply"]["model"],
        model_dir=(
            f"results/models/{config['apply']['model']}"
            if config["apply"]["model"] in LEARNED
            else None
        ),
        force=config["apply"]["force"],
        estimate_table=config["apply"]["estimate_table"],
        stereo=STEREO,
        table_file=config["compression"]["table_file"],
        infer=infer_options(config["apply"]["model"], scene=True),
        chain=config["compression"]["chain"],
        calibration_dir=config["compression"]["calibration_dir"],
    log:
        rule_log("apply_pair", "name"),
    benchmark:
        rule_benchmark("apply_pair", "name")
    threads: 2
    resources:
        mem_mb=6000,
        runtime=30,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/apply.py"


rule apply:
    input:
        stage_apply,


checkpoint pair_products:
    output:
        pairs="results/apply_all/pairs.csv",
        rejected="results/apply_all/rejected.csv",
    params:
        folder=config["apply"]["folder"],
        limits=config["pairs"],
    log:
        rule_log("pair_products"),
    benchmark:
        rule_benchmark("pair_products")
    threads: 1
    resources:
        mem_mb=2000,
        runtime=30,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/pair_products.py"


rule apply_folder_pair:
    input:
        unpack(apply_folder_inputs),
    output:
        disparity="results/apply_all/{pair}/disparity_corrected.tif",
        sigma="results/apply_all/{pair}/sigma.tif",
        dem="results/apply_all/{pair}/dem.tif",
        hillshade="results/apply_all/{pair}/hillshade.png",
        hillshade_tif="results/apply_all/{pair}/hillshade.tif",
        products=directory("results/apply_all/{pair}/dequantized"),
        info="results/apply_all/{pair}/info.json",
    params:
        method=None if config["apply"]["model_dir"] else config["apply"]["model"],
        model_dir=apply_model_dir(),
        force=config["apply"]["force"],
        estimate_table=config["apply"]["estimate_table"],
        float32=config["apply"]["float"],
        stereo=STEREO,
        table_file=config["compression"]["table_file"],
        infer=infer_options(config["apply"]["model"], scene=True),
        chain=config["compression"]["chain"],
        calibration_dir=config["compression"]["calibration_dir"],
    log:
        rule_log("apply_folder_pair", "pair"),
    benchmark:
        rule_benchmark("apply_folder_pair", "pair")
    threads: 2
    resources:
        mem_mb=8000,
        runtime=30,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/apply_folder_pair.py"


rule apply_summary:
    input:
        infos=all_apply_folder_infos,
        aligns=all_apply_folder_aligns,
        pairs="results/apply_all/pairs.csv",
        rejected="results/apply_all/rejected.csv",
    output:
        summary="results/apply_all/summary.csv",
        markdown="results/apply_all/summary.md",
    log:
        rule_log("apply_summary"),
    benchmark:
        rule_benchmark("apply_summary")
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/apply_summary.py"


rule apply_all:
    input:
        stage_apply_all,


rule dequantize_pair:
    input:
        unpack(apply_folder_products),
    output:
        products=directory("results/dequantized/{pair}"),
        info="results/dequantized/{pair}.json",
    params:
        float32=config["apply"]["float"],
        prior=config["apply"]["prior"],
        estimate_table=config["apply"]["estimate_table"],
        stereo=STEREO,
        table_file=config["compression"]["table_file"],
        cross_view=config["dequant"]["cross_view"] if config["apply"]["cross_view"] else None,
    log:
        rule_log("dequantize_pair", "pair"),
    benchmark:
        rule_benchmark("dequantize_pair", "pair")
    threads: 2
    resources:
        mem_mb=8000,
        runtime=30,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/dequantize_pair.py"


rule dequantize_all:
    input:
        stage_dequantize_all,
