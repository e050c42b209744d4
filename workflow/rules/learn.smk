# Stage 5: learn the residual (train), predict it (infer) and score it (evaluate).


rule train:
    input:
        index="results/tiles/index.csv",
        stats="results/tiles/stats.json",
        shards=all_shards,
    output:
        model="results/models/{learned}/model.json",
        weights="results/models/{learned}/model.safetensors",
        log_csv="results/models/{learned}/train_log.csv",
        loss=report(
            "results/models/{learned}/loss.png",
            caption="../report/loss.rst",
            category="5. Training",
            labels={"method": "{learned}"},
        ),
    params:
        train=lambda wc: {"device": config["train"]["device"], **config["train"].get(wc.learned, {})},
    log:
        rule_log("train", "learned"),
    benchmark:
        rule_benchmark("train", "learned")
    threads: 2
    resources:
        mem_mb=8000,
        runtime=240,
        gpu=1 if config["train"]["device"] == "cuda" else 0,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/train.py"


rule train_all:
    input:
        stage_train,


rule infer:
    input:
        index="results/tiles/index.csv",
        stats="results/tiles/stats.json",
        shards=all_shards,
        model=lambda wc: model_files(wc.method),
    output:
        predictions="results/predictions/{method}/tiles/meta.json",
    params:
        infer=lambda wc: infer_options(wc.method),
    log:
        rule_log("infer", "method"),
    benchmark:
        rule_benchmark("infer", "method")
    threads: 2
    resources:
        mem_mb=6000,
        runtime=60,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/infer.py"


rule infer_all:
    input:
        stage_infer,


rule evaluate:
    input:
        index="results/tiles/index.csv",
        stats="results/tiles/stats.json",
        predictions=all_predictions,
        pairs="results/pairs.csv",
    output:
        per_pair=report(
            "results/metrics/per_pair.csv",
            caption="../report/metrics.rst",
            category="6. Evaluation",
        ),
        overall=report(
            "results/metrics/overall.csv",
            caption="../report/metrics.rst",
            category="6. Evaluation",
        ),
        overall_clean="results/metrics/overall_clean.csv",
        markdown="results/metrics/metrics.md",
        residual_maps=report(
            "results/metrics/residual_maps.png",
            caption="../report/residual_maps.rst",
            category="6. Evaluation",
        ),
        hist2d=report(
            "results/metrics/hist2d.png",
            caption="../report/hist2d.rst",
            category="6. Evaluation",
        ),
    params:
        methods=METHODS,
        max_tiles=config["infer"].get("max_tiles"),
    log:
        rule_log("evaluate"),
    benchmark:
        rule_benchmark("evaluate")
    threads: 1
    resources:
        mem_mb=6000,
        runtime=30,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/evaluate.py"


rule evaluate_all:
    input:
        stage_evaluate,
