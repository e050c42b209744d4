# The training-free `dequant` correction: a coefficient prior per table, then every compressed
# pair dequantized (each image in its own 8x8 grid) and rematched.


rule dequant_prior:
    input:
        images=dequant_prior_images,
    output:
        prior="results/dequant/priors/{table}.json",
    params:
        kind=config["dequant"]["prior"],
        n_activity_classes=config["dequant"]["n_activity_classes"],
        table_file=config["compression"]["table_file"],
        dn_per_count=config["compression"]["dn_per_count"],
        chain=config["compression"]["chain"],
        calibration_dir=config["compression"]["calibration_dir"],
    log:
        rule_log("dequant_prior", "table"),
    benchmark:
        rule_benchmark("dequant_prior", "table")
    threads: 1
    resources:
        mem_mb=4000,
        runtime=20,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/dequant_prior.py"


rule dequant:
    input:
        unpack(lambda wc: compressed_products(wc.pair, wc.table)),
        prior="results/dequant/priors/{table}.json",
    output:
        disparity="results/dequant/{pair}/{table}/disparity.tif",
        disparity_mean="results/dequant/{pair}/{table}/disparity_mean.tif",
        disparity_cross="results/dequant/{pair}/{table}/disparity_cross.tif",
        quality="results/dequant/{pair}/{table}/quality.tif",
        info="results/dequant/{pair}/{table}/info.json",
        tc1_dq="results/dequant/{pair}/{table}/TC1_dq.tif",
        tc2_dq="results/dequant/{pair}/{table}/TC2_dq.tif",
    params:
        stereo=STEREO,
        table_file=config["compression"]["table_file"],
        n_samples=config["dequant"]["n_samples"],
        noise=config["dequant"]["noise"],
        seed=config["dequant"]["seed"],
        dn_per_count=config["compression"]["dn_per_count"],
        cross_view=config["dequant"]["cross_view"],
        chain=config["compression"]["chain"],
        calibration=config["dequant"]["calibration"],
        calibration_dir=config["compression"]["calibration_dir"],
    log:
        rule_log("dequant", "pair", "table"),
    benchmark:
        rule_benchmark("dequant", "pair", "table")
    threads: MATCH_THREADS
    resources:
        mem_mb=6000,
        runtime=30,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/dequant.py"


rule dequant_gain:
    input:
        unpack(dequant_gain_inputs),
    output:
        gain="results/dequant/gains/{table}.json",
        figure=report(
            "results/dequant/gains/{table}.png",
            caption="../report/dequant_weights.rst",
            category="5. Training",
            subcategory="dequant weights",
            labels={"table": "{table}"},
        ),
    params:
        dequant={
            "n_samples": config["dequant"]["n_samples"],
            "noise": config["dequant"]["noise"],
            "seed": config["dequant"]["seed"],
            "dn_per_count": config["compression"]["dn_per_count"],
            "cross_view": config["dequant"]["cross_view"],
            "chain": config["compression"]["chain"],
        },
        stereo=STEREO,
        modulate=config["dequant"]["modulate"],
    log:
        rule_log("dequant_gain", "table"),
    benchmark:
        rule_benchmark("dequant_gain", "table")
    threads: 1
    resources:
        mem_mb=4000,
        runtime=10,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/dequant_gain.py"


rule dequant_all:
    input:
        stage_dequant,
