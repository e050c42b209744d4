# Stage 2: simulate onboard DCT compression of each selected pair with each table.


rule compress:
    input:
        unpack(uncompressed_products),
    output:
        tc1="results/compressed/{pair}/{table}/TC1.lbl",
        tc1_img="results/compressed/{pair}/{table}/TC1.img",
        tc2="results/compressed/{pair}/{table}/TC2.lbl",
        tc2_img="results/compressed/{pair}/{table}/TC2.img",
    params:
        table_file=config["compression"]["table_file"],
        dn_per_count=config["compression"]["dn_per_count"],
        chain=config["compression"]["chain"],
        calibration_dir=config["compression"]["calibration_dir"],
    log:
        rule_log("compress", "pair", "table"),
    benchmark:
        rule_benchmark("compress", "pair", "table")
    threads: 1
    resources:
        mem_mb=1500,
        runtime=10,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/compress.py"


rule compress_all:
    input:
        stage_compress,
