# Stage 0 (default data): synthetic TC stereo scenes with truth DEM and disparity.


rule synthesize:
    output:
        scene="results/synthetic/{scene}/scene.json",
        figure=report(
            "results/synthetic/{scene}/overview.png",
            caption="../report/synthetic.rst",
            category="1. Pairs",
            subcategory="Synthetic scenes",
            labels={"scene": "{scene}"},
        ),
    params:
        seed=config["synthetic"]["seed"],
        shape=config["synthetic"]["shape"],
        n_scenes=config["synthetic"]["n_pairs"],
        # the onboard chain's scenes carry the ground calibration (docs/onboard.md)
        scene_kwargs={
            "ground_calibration": config["compression"]["chain"] == "onboard",
            **config["synthetic"]["scene"],
        },
        low_orbit_scenes=config["synthetic"].get("low_orbit_scenes", []),
        textures=config["catalog"].get("textures", []),
        texture_pairs=config["synthetic"].get("texture_pairs", 1),
        texture_oversample=config["synthetic"].get("texture_oversample", 2.0),
    log:
        rule_log("synthesize", "scene"),
    benchmark:
        rule_benchmark("synthesize", "scene")
    threads: 1
    resources:
        mem_mb=3000,
        runtime=20,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/synthesize.py"


rule synthesize_all:
    input:
        stage_synthesize,
