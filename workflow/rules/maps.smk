# Stage 6b: map-projected DEMs (as the Ames Stereo Pipeline's point2dem) and, with
# dem.reference, their alignment to a reference DEM (pc_align + geodiff). docs/maps.md.


rule dem_map:
    input:
        unpack(dem_map_inputs),
    output:
        **{f"{v}__{s}": f"results/dem_map/{{pair}}/{v}/{s}.tif" for v, s in DEM_MAP_NAMES},
        **{
            f"sigma__{v}__{s}": f"results/dem_map/{{pair}}/{v}/{s}_sigma.tif"
            for v, s in DEM_MAP_NAMES
        },
    params:
        projection=config["dem"]["projection"],
        posting_m=config["dem"]["posting_m"],
    log:
        rule_log("dem_map", "pair"),
    benchmark:
        rule_benchmark("dem_map", "pair")
    threads: 1
    resources:
        mem_mb=3000,
        runtime=10,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/dem_map.py"


rule apply_map:
    input:
        unpack(apply_map_inputs),
    output:
        dem="results/apply/{name}/dem_map.tif",
        **(
            {
                "sigma": "results/apply/{name}/dem_sigma.tif",
                "sigma_map": "results/apply/{name}/dem_map_sigma.tif",
            }
            if apply_uncertainty_model()
            else {}
        ),
        **(
            {
                "aligned": "results/apply/{name}/aligned.tif",
                "diff": "results/apply/{name}/diff.tif",
                "align": "results/apply/{name}/align.json",
            }
            if config["dem"]["reference"]
            else {}
        ),
    params:
        projection=config["dem"]["projection"],
        posting_m=config["dem"]["posting_m"],
    log:
        rule_log("apply_map", "name"),
    benchmark:
        rule_benchmark("apply_map", "name")
    threads: 1
    resources:
        mem_mb=3000,
        runtime=10,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/apply_map.py"


rule dem_reference:
    input:
        unpack(dem_reference_inputs),
    output:
        reference="results/dem_map/{pair}/reference.tif",
        **{
            f"{kind}__{v}__{s}": f"results/dem_map/{{pair}}/{v}/{s}_{kind}.{ext}"
            for v, s in DEM_MAP_NAMES
            for kind, ext in (("aligned", "tif"), ("diff", "tif"), ("align", "json"))
        },
        table="results/dem_map/{pair}/alignment.csv",
        hillshade=report(
            "results/dem_map/{pair}/hillshade_map.png",
            caption="../report/dem_map_hillshade.rst",
            category="7. DEMs",
            labels={"pair": "{pair}", "figure": "map-projected hillshade"},
        ),
    params:
        demo=config["dem"]["demo_reference"],
        projection=config["dem"]["projection"],
        posting_m=config["dem"]["posting_m"],
    log:
        rule_log("dem_reference", "pair"),
    benchmark:
        rule_benchmark("dem_reference", "pair")
    threads: 1
    resources:
        mem_mb=3000,
        runtime=10,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/dem_reference.py"


rule dem_alignment_summary:
    input:
        tables=lambda wc: [f"results/dem_map/{p}/alignment.csv" for p in demo_reference_pairs()],
    output:
        table=report(
            "results/dem_map/alignment.csv",
            caption="../report/dem_alignment.rst",
            category="7. DEMs",
        ),
    log:
        rule_log("dem_alignment_summary"),
    benchmark:
        rule_benchmark("dem_alignment_summary")
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/dem_alignment_summary.py"


rule apply_folder_map:
    input:
        unpack(apply_folder_map_inputs),
    output:
        dem="results/apply_all/{pair}/dem_map.tif",
        **(
            {
                "sigma": "results/apply_all/{pair}/dem_sigma.tif",
                "sigma_map": "results/apply_all/{pair}/dem_map_sigma.tif",
            }
            if config["dem"]["uncertainty_model"]
            else {}
        ),
        **(
            {
                "aligned": "results/apply_all/{pair}/aligned.tif",
                "diff": "results/apply_all/{pair}/diff.tif",
                "align": "results/apply_all/{pair}/align.json",
            }
            if config["dem"]["reference"]
            else {}
        ),
    params:
        projection=config["dem"]["projection"],
        posting_m=config["dem"]["posting_m"],
    log:
        rule_log("apply_folder_map", "pair"),
    benchmark:
        rule_benchmark("apply_folder_map", "pair")
    threads: 1
    resources:
        mem_mb=3000,
        runtime=10,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/apply_map.py"


rule apply_footprints:
    input:
        summary="results/apply_all/summary.csv",
        pairs="results/apply_all/pairs.csv",
        infos=all_apply_folder_infos,
        aligns=all_apply_folder_aligns,
    output:
        footprints="results/apply_all/footprints.geojson",
    log:
        rule_log("apply_footprints"),
    benchmark:
        rule_benchmark("apply_footprints")
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    conda:
        "../../envs/kaguyadem.yaml"
    script:
        "../scripts/apply_footprints.py"
