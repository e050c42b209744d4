# Configuration validation, the pair table and every input function of the workflow.

import os
import sys
from pathlib import Path
from types import SimpleNamespace

from snakemake.exceptions import WorkflowError
from snakemake.utils import validate

REPO = Path(workflow.basedir)
# The library is imported from this checkout; Snakemake's script preamble hands this
# sys.path on to every job (also under --use-conda and on cluster nodes).
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from kaguyadem.errors import KaguyaDemError  # noqa: E402
from kaguyadem.workflow import (  # noqa: E402
    check_config,
    config_error_keys,
    config_file_holding,
    schema_error_keys,
    schema_error_line,
)

# the config files in the order they were merged: the Snakefile's config/config.yaml (read
# from the workflow's folder whatever --directory says), then each --configfile (Snakemake
# lists the command line's first)
DEFAULT_CONFIG = str(REPO / "config" / "config.yaml")
CONFIG_FILES = [DEFAULT_CONFIG] + [
    str(p) for p in workflow.configfiles if str(p) != DEFAULT_CONFIG
]

try:
    validate(config, schema=str(REPO / "config" / "schema.yaml"))
except WorkflowError as exc:
    holder = config_file_holding(CONFIG_FILES, schema_error_keys(exc))
    raise WorkflowError(schema_error_line(holder, exc)) from None

try:
    SETTINGS = check_config(config, CONFIG_FILES[-1])
except KaguyaDemError as exc:
    holder = config_file_holding(CONFIG_FILES, config_error_keys(exc.problem))
    raise WorkflowError(f"{holder}: {exc.problem}") from None

TABLES = SETTINGS.tables
METHODS = SETTINGS.methods
LEARNED = SETTINGS.learned_methods
DEM_TABLES = SETTINGS.dem_tables
DEM_METHODS = SETTINGS.dem_methods
# the matcher's threads (stereo.threads, MatchParams' default 2) are the matching rules' threads
MATCH_THREADS = int(config.get("stereo", {}).get("threads", 2))
# the matcher's settings as the rules' params, without its threads: params decide whether a
# job's outputs are stale, and the thread count does not change a disparity (the same to the
# bit with 1, 2 and 4 threads); each matching job passes its own threads to the matcher
STEREO = {k: v for k, v in config.get("stereo", {}).items() if k != "threads"}
# the training-free dequant correction: its rematched disparity goes into every tile shard
DEQUANT = "dequant" in METHODS
SCENES = SETTINGS.scenes


wildcard_constraints:
    pair=r"[A-Za-z0-9_\-]+",
    scene=r"scene\d+",
    table=r"[A-Za-z0-9_]+",
    variant=r"[A-Za-z0-9_]+",
    method="|".join(METHODS) if METHODS else "none",
    learned="|".join(LEARNED) if LEARNED else "unet",
    source=r"raw|" + "|".join(METHODS),
    name=r"[A-Za-z0-9_\-]+",


def rule_log(rule, *wildcards):
    """logs/<rule>/<wildcards>.log"""
    stem = "_".join("{%s}" % w for w in wildcards) if wildcards else rule
    return f"logs/{rule}/{stem}.log"


def rule_benchmark(rule, *wildcards):
    """benchmarks/<rule>/<wildcards>.tsv"""
    stem = "_".join("{%s}" % w for w in wildcards) if wildcards else rule
    return f"benchmarks/{rule}/{stem}.tsv"


# --- the pair table (checkpoint output) ------------------------------------------------
_PAIRS_CACHE = {}


def pairs_frame():
    """The pair table, read once per version of results/pairs.csv (input functions ask for
    it hundreds of times while the DAG is built)."""
    from kaguyadem.io.pairs import read_pairs

    path = checkpoints.select_pairs.get().output.pairs
    key = (str(path), os.stat(path).st_mtime_ns)
    if key not in _PAIRS_CACHE:
        _PAIRS_CACHE.clear()
        _PAIRS_CACHE[key] = read_pairs(path)
    return _PAIRS_CACHE[key]


def pair_ids(wildcards=None):
    return list(pairs_frame()["pair_id"])


def pair_row(pair):
    frame = pairs_frame()
    rows = frame[frame["pair_id"] == pair]
    if rows.empty:
        raise WorkflowError(f"results/pairs.csv: no pair {pair!r}")
    return rows.iloc[0]


def test_pair_ids(wildcards=None):
    from kaguyadem.learn.tiles import test_pairs

    frame = pairs_frame()
    textures = dict(zip(frame["pair_id"], frame["texture"]))
    return test_pairs(list(frame["pair_id"]), textures=textures, **SETTINGS.split_kwargs)


# --- input functions ---------------------------------------------------------------------
def catalog_inputs(wildcards):
    if config["catalog"]["source"] == "synthetic":
        return expand("results/synthetic/{scene}/scene.json", scene=SCENES)
    return []


def uncompressed_products(wildcards):
    row = pair_row(wildcards.pair)
    return {"tc1": row["tc1_path"], "tc2": row["tc2_path"]}


def compressed_products(pair, table):
    base = f"results/compressed/{pair}/{table}"
    return {"tc1": f"{base}/TC1.lbl", "tc2": f"{base}/TC2.lbl"}


def disparity_inputs(wildcards):
    if wildcards.variant == "uncompressed":
        return uncompressed_products(wildcards)
    return compressed_products(wildcards.pair, wildcards.variant)


def disparity_file(pair, variant):
    return f"results/disparity/{pair}/{variant}/disparity.tif"


def truth_inputs(wildcards):
    row = pair_row(wildcards.pair)
    return {k: row[f"{k}_path"] for k in ("truth_dem", "truth_disparity") if row[f"{k}_path"]}


def train_pair_ids(wildcards=None):
    """The pairs the dequant prior and weights are fitted on: those with no test tile; with
    the random tile split (split.by: tile) every pair has training tiles, so every pair."""
    if SETTINGS.split_kwargs["by"] == "tile":
        return pair_ids()
    test = set(test_pair_ids())
    return [p for p in pair_ids() if p not in test]


def dequant_file(pair, table, name="disparity"):
    return f"results/dequant/{pair}/{table}/{name}.tif"


def dequant_gain_inputs(wildcards):
    """The training pairs' compressed, dequantized and uncompressed disparities of a table,
    and their compressed TC1 products (the covariates of the modulated weights)."""
    pairs = train_pair_ids()
    return {
        "tc1_c": [compressed_products(p, wildcards.table)["tc1"] for p in pairs],
        "disp_c": [disparity_file(p, wildcards.table) for p in pairs],
        "disp_dq": [dequant_file(p, wildcards.table) for p in pairs],
        "disp_dq_mean": [dequant_file(p, wildcards.table, "disparity_mean") for p in pairs],
        "disp_dq_cross": [dequant_file(p, wildcards.table, "disparity_cross") for p in pairs],
        "disp_u": [disparity_file(p, "uncompressed") for p in pairs],
    }


def dequant_prior_images(wildcards):
    """Uncompressed TC1 and TC2 products of the training pairs (the fitted prior's data)."""
    if config["dequant"]["prior"] != "fitted":
        return []
    frame = pairs_frame().set_index("pair_id")
    pairs = train_pair_ids()[: config["dequant"]["max_prior_pairs"]]
    return [frame.loc[p, col] for p in pairs for col in ("tc1_path", "tc2_path")]


def tile_inputs(wildcards):
    inputs = {
        **compressed_products(wildcards.pair, wildcards.table),
        "disp_c": disparity_file(wildcards.pair, wildcards.table),
        "disp_u": disparity_file(wildcards.pair, "uncompressed"),
        **truth_inputs(wildcards),
    }
    inputs.update(scene_planes(wildcards.pair, wildcards.table))
    return inputs


def all_shards(wildcards):
    return [f"results/tiles/shards/{pair}/{table}.npz" for pair in pair_ids() for table in TABLES]


def shift_experiment_images(wildcards):
    frame = pairs_frame()
    return list(frame["tc1_path"].iloc[: config["shift_experiment"]["max_scenes"]])


def model_files(method):
    if method in LEARNED:
        return [f"results/models/{method}/model.json"]
    return []


def all_models(wildcards=None):
    return [f for m in LEARNED for f in model_files(m)]


def all_predictions(wildcards=None):
    return expand("results/predictions/{method}/tiles/meta.json", method=METHODS)


def scene_planes(pair, table):
    """The optional planes of a compressed (pair, table), as the tile stage stores them."""
    folder = f"results/disparity/{pair}/{table}"
    planes = {"quality": f"{folder}/quality.tif", "sigma_px": f"{folder}/sigma.tif"}
    if DEQUANT:
        base = f"results/dequant/{pair}/{table}"
        planes.update(
            disp_dq=f"{base}/disparity.tif",
            disp_dq_mean=f"{base}/disparity_mean.tif",
            disp_dq_cross=f"{base}/disparity_cross.tif",
            tc1_dq=f"{base}/TC1_dq.tif",
            tc2_dq=f"{base}/TC2_dq.tif",
            dequant_gain=f"results/dequant/gains/{table}.json",
        )
    return planes


def infer_scene_inputs(wildcards):
    return {
        **compressed_products(wildcards.pair, wildcards.table),
        "disparity": disparity_file(wildcards.pair, wildcards.table),
        "stats": "results/tiles/stats.json",
        "model": model_files(wildcards.method),
        **scene_planes(wildcards.pair, wildcards.table),
    }


def scene_residual(method, pair, table):
    return f"results/predictions/{method}/scenes/{pair}/{table}.tif"


def dem_inputs(wildcards):
    inputs = {"tc1": uncompressed_products(wildcards)["tc1"]}
    if wildcards.variant == "uncompressed":
        inputs["disparity"] = disparity_file(wildcards.pair, "uncompressed")
        return inputs
    inputs["disparity"] = disparity_file(wildcards.pair, wildcards.variant)
    if wildcards.source != "raw":
        inputs["residual"] = scene_residual(wildcards.source, wildcards.pair, wildcards.variant)
    return inputs


def dem_compare_inputs(wildcards):
    base = f"results/dem/{wildcards.pair}"
    inputs = {
        "reference": f"{base}/uncompressed/raw.tif",
        "compressed": f"{base}/{wildcards.table}/raw.tif",
        "tc1": uncompressed_products(wildcards)["tc1"],
        **{f"dem_{m}": f"{base}/{wildcards.table}/{m}.tif" for m in DEM_METHODS},
    }
    truth = truth_inputs(wildcards)
    if "truth_dem" in truth:
        inputs["truth_dem"] = truth["truth_dem"]
    return inputs


def all_dem_metrics(wildcards):
    return [
        f"results/dem/{pair}/{table}/metrics.csv"
        for pair in test_pair_ids()
        for table in DEM_TABLES
    ]


#: (variant, source) of every TC1-geometry DEM of a test pair that rule dem_map projects
DEM_MAP_NAMES = [("uncompressed", "raw")] + [
    (table, source) for table in DEM_TABLES for source in ["raw", *DEM_METHODS]
]


def dem_map_inputs(wildcards):
    inputs = {"tc1": uncompressed_products(wildcards)["tc1"]}
    for variant, source in DEM_MAP_NAMES:
        inputs[f"{variant}__{source}"] = f"results/dem/{wildcards.pair}/{variant}/{source}.tif"
        inputs[f"sigma__{variant}__{source}"] = (
            f"results/dem/{wildcards.pair}/{variant}/{source}_sigma.tif"
        )
    return inputs


def _d0(row):
    d0 = row["d0_px"]
    return None if d0 in (None, "") or (isinstance(d0, float) and d0 != d0) else float(d0)


def uncertainty_training(wildcards=None):
    """What uncertainty_fit reads, per training pair with a truth: its uncompressed
    match and every table's compressed match and dequant rematch."""
    entries = []
    for pair in train_pair_ids():
        row = pair_row(pair)
        if not row["truth_dem_path"]:
            continue
        tables = {}
        for table in TABLES:
            files = {
                **compressed_products(pair, table),
                "disparity": disparity_file(pair, table),
                "sigma": f"results/disparity/{pair}/{table}/sigma.tif",
            }
            if DEQUANT:
                files.update(
                    disp_dq=dequant_file(pair, table),
                    disp_dq_mean=dequant_file(pair, table, "disparity_mean"),
                    disp_dq_cross=dequant_file(pair, table, "disparity_cross"),
                    dequant_gain=f"results/dequant/gains/{table}.json",
                )
            tables[table] = files
        entries.append(
            {
                "pair": pair,
                "d0_px": _d0(row),
                "truth_dem": row["truth_dem_path"],
                "tc1": row["tc1_path"],
                "disparity": disparity_file(pair, "uncompressed"),
                "sigma": f"results/disparity/{pair}/uncompressed/sigma.tif",
                "tables": tables,
            }
        )
    return entries


def uncertainty_fit_inputs(wildcards):
    files = []
    for e in uncertainty_training():
        files += [e["truth_dem"], e["tc1"], e["disparity"], e["sigma"]]
        files += [f for t in e["tables"].values() for f in t.values()]
    return {"files": list(dict.fromkeys(files))}


def dem_uncertainty_inputs(wildcards):
    pair = wildcards.pair
    inputs = {
        "model": "results/dem/uncertainty/model.json",
        "tc1": uncompressed_products(wildcards)["tc1"],
        "sigma__uncompressed": f"results/disparity/{pair}/uncompressed/sigma.tif",
        **{f"dem__{v}__{s}": f"results/dem/{pair}/{v}/{s}.tif" for v, s in DEM_MAP_NAMES},
    }
    for table in DEM_TABLES:
        inputs[f"sigma__{table}"] = f"results/disparity/{pair}/{table}/sigma.tif"
        inputs[f"tc1c__{table}"] = compressed_products(pair, table)["tc1"]
    truth = truth_inputs(wildcards)
    if "truth_dem" in truth:
        inputs["truth_dem"] = truth["truth_dem"]
    return inputs


def demo_reference_pairs(wildcards=None):
    """The test pairs that dem_reference checks: those with a truth DEM, when
    dem.demo_reference is set."""
    if not config["dem"]["demo_reference"]:
        return []
    return [p for p in test_pair_ids() if pair_row(p)["truth_dem_path"]]


def dem_reference_inputs(wildcards):
    return {
        "truth_dem": pair_row(wildcards.pair)["truth_dem_path"],
        "tc1": uncompressed_products(wildcards)["tc1"],
        **{
            f"dem__{v}__{s}": f"results/dem_map/{wildcards.pair}/{v}/{s}.tif"
            for v, s in DEM_MAP_NAMES
        },
    }


def apply_uncertainty_model():
    """The height-uncertainty calibration `apply` uses: dem.uncertainty_model, else this
    run's own (of uncertainty_fit) when its catalog is synthetic (its pairs have a truth);
    else none. Decided from the config alone: rule outputs depend on it."""
    if config["dem"]["uncertainty_model"]:
        return config["dem"]["uncertainty_model"]
    if config["catalog"]["source"] == "synthetic":
        return "results/dem/uncertainty/model.json"
    return None


def apply_map_inputs(wildcards):
    spec = apply_specs()[wildcards.name]
    inputs = {"dem": f"results/apply/{wildcards.name}/dem.tif", "tc1": spec["tc1"]}
    if config["dem"]["reference"]:
        inputs["reference"] = config["dem"]["reference"]
    if apply_uncertainty_model():
        inputs["uncertainty_model"] = apply_uncertainty_model()
        inputs["sigma_px"] = f"results/apply/{wildcards.name}/sigma.tif"
        inputs["info"] = f"results/apply/{wildcards.name}/info.json"
    return inputs


def apply_specs(wildcards=None):
    """The pairs the `apply` target corrects: config apply.pairs, or the demo's own."""
    if config["apply"]["pairs"]:
        return {p["name"]: p for p in config["apply"]["pairs"]}
    pair = test_pair_ids()[0]
    table = DEM_TABLES[0]
    products = compressed_products(pair, table)
    return {f"{pair}_{table}": {"name": f"{pair}_{table}", "table": table, **products}}


def apply_inputs(wildcards):
    spec = apply_specs()[wildcards.name]
    method = config["apply"]["model"]
    inputs = {"tc1": spec["tc1"], "tc2": spec["tc2"], "model": model_files(method)}
    table = spec.get("table")
    uses_dq = method == "dequant" or "disp_dq" in str(config["train"].get(method, {}).get("model"))
    if DEQUANT and uses_dq and table in TABLES:
        inputs["prior"] = f"results/dequant/priors/{table}.json"
        inputs["dequant_gain"] = f"results/dequant/gains/{table}.json"
    return inputs


def all_apply(wildcards):
    return [f"results/apply/{name}/dem.tif" for name in apply_specs()]


def infer_options(method, scene=False):
    """Inference options of a method: the shared ones plus its own sub-section."""
    shared = {k: v for k, v in config["infer"].items() if not isinstance(v, dict)}
    if scene:
        shared.pop("max_tiles", None)
    return {"device": config["train"]["device"], **shared, **config["infer"].get(method, {})}


# ---------------------------------------------------------------------------------------
# Stage targets. Each requests *every* output of every job of its stage: Snakemake reruns a
# job with a missing output only when a job or target asks for that very file, so a job
# interrupted between two of its outputs (disparity.tif written, info.json not) would
# otherwise stay half-done after the documented recovery.


def job_outputs(rule, **wildcards):
    """Every output file of the job of ``rule`` with these wildcards."""
    return [expand(str(pattern), **wildcards)[0] for pattern in getattr(rules, rule).output]


def stage_synthesize(wildcards=None):
    if config["catalog"]["source"] != "synthetic":
        return []
    return [f for scene in SCENES for f in job_outputs("synthesize", scene=scene)]


def stage_select(wildcards=None):
    return job_outputs("select_pairs")


def stage_compress(wildcards=None):
    return [
        f
        for pair in pair_ids()
        for table in TABLES
        for f in job_outputs("compress", pair=pair, table=table)
    ]


def stage_disparity(wildcards=None):
    return [
        f
        for pair in pair_ids()
        for variant in ["uncompressed", *TABLES]
        for f in job_outputs("disparity", pair=pair, variant=variant)
    ] + job_outputs("shift_experiment")


def stage_tile(wildcards=None):
    return [
        f for pair in pair_ids() for table in TABLES for f in job_outputs("tile", pair=pair, table=table)
    ] + job_outputs("tile_index")


def all_dequant_gains(wildcards=None):
    """Every table's dequant weights (the report's table of the blend); none without dequant."""
    if not DEQUANT:
        return []
    return [f"results/dequant/gains/{table}.json" for table in TABLES]


def stage_dequant(wildcards=None):
    if not DEQUANT:
        return []
    return [
        f
        for pair in pair_ids()
        for table in TABLES
        for f in job_outputs("dequant", pair=pair, table=table)
    ] + [
        f
        for table in TABLES
        for rule in ("dequant_prior", "dequant_gain")
        for f in job_outputs(rule, table=table)
    ]


def stage_train(wildcards=None):
    return [f for learned in LEARNED for f in job_outputs("train", learned=learned)]


def stage_infer(wildcards=None):
    return [f for method in METHODS for f in job_outputs("infer", method=method)]


def stage_evaluate(wildcards=None):
    return job_outputs("evaluate")


def stage_dem(wildcards=None):
    files = []
    for pair in test_pair_ids():
        for table in DEM_TABLES:
            wc = SimpleNamespace(pair=pair, table=table)
            files += job_outputs("dem_compare", pair=pair, table=table)
            files += [f for k, f in dem_compare_inputs(wc).items() if k not in ("tc1", "truth_dem")]
            files += [scene_residual(m, pair, table) for m in DEM_METHODS]
        files += job_outputs("dem_map", pair=pair)
        files += job_outputs("dem_uncertainty", pair=pair)
    files += job_outputs("uncertainty_fit") + job_outputs("uncertainty_summary")
    if demo_reference_pairs():
        files += [f for p in demo_reference_pairs() for f in job_outputs("dem_reference", pair=p)]
        files += job_outputs("dem_alignment_summary")
    return list(dict.fromkeys(files)) + job_outputs("dem_summary")


def stage_apply(wildcards=None):
    return [
        f
        for name in apply_specs()
        for rule in ("apply_pair", "apply_map")
        for f in job_outputs(rule, name=name)
    ]


# --- apply_all: the compressed pairs of a folder (checkpoint pair_products) --------------
def apply_folder_frame():
    from kaguyadem.io.pairs import read_pairs

    return read_pairs(checkpoints.pair_products.get().output.pairs)


def apply_folder_row(pair):
    frame = apply_folder_frame()
    rows = frame[frame["pair_id"] == pair]
    if rows.empty:
        raise WorkflowError(f"results/apply_all/pairs.csv: no pair {pair!r}")
    return rows.iloc[0]


def apply_model_dir():
    """The model folder of apply: the user's apply.model_dir, else this run's model."""
    if config["apply"]["model_dir"]:
        return config["apply"]["model_dir"]
    model = config["apply"]["model"]
    return f"results/models/{model}" if model in LEARNED else None


def apply_folder_products(wildcards):
    row = apply_folder_row(wildcards.pair)
    return {"tc1": row["tc1_path"], "tc2": row["tc2_path"]}


def apply_folder_inputs(wildcards):
    """A folder pair's products, the user's weights / prior / model when given; only a
    learned model of this run (no model_dir) brings in the training."""
    inputs = apply_folder_products(wildcards)
    for key in ("weights", "prior"):
        if config["apply"][key]:
            inputs[key] = config["apply"][key]
    if config["apply"]["model_dir"]:
        inputs["model"] = str(Path(config["apply"]["model_dir"]) / "model.json")
    elif config["apply"]["model"] in LEARNED:
        inputs["model"] = model_files(config["apply"]["model"])
    return inputs


def all_apply_folder_infos(wildcards):
    return [f"results/apply_all/{pair}/info.json" for pair in apply_folder_frame()["pair_id"]]


def apply_folder_map_inputs(wildcards):
    inputs = {
        "dem": f"results/apply_all/{wildcards.pair}/dem.tif",
        "tc1": apply_folder_row(wildcards.pair)["tc1_path"],
    }
    if config["dem"]["reference"]:
        inputs["reference"] = config["dem"]["reference"]
    if config["dem"]["uncertainty_model"]:
        inputs["uncertainty_model"] = config["dem"]["uncertainty_model"]
        inputs["sigma_px"] = f"results/apply_all/{wildcards.pair}/sigma.tif"
        inputs["info"] = f"results/apply_all/{wildcards.pair}/info.json"
    return inputs


def all_apply_folder_aligns(wildcards):
    """Every folder pair's align.json (of apply_folder_map), with dem.reference; else none."""
    if not config["dem"]["reference"]:
        return []
    return [f"results/apply_all/{pair}/align.json" for pair in apply_folder_frame()["pair_id"]]


def stage_apply_all(wildcards=None):
    files = [
        f
        for pair in apply_folder_frame()["pair_id"]
        for rule in ("apply_folder_pair", "apply_folder_map")
        for f in job_outputs(rule, pair=pair)
    ]
    files += job_outputs("pair_products") + job_outputs("apply_summary")
    return files + job_outputs("apply_footprints")


def stage_dequantize_all(wildcards=None):
    pairs = apply_folder_frame()["pair_id"]
    return [f for pair in pairs for f in job_outputs("dequantize_pair", pair=pair)]
