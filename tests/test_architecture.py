"""The shape of the project: one registry of methods, one stage module per rule file, small
modules, a validated ``stereo:`` block, and no tracked file naming a path that is not there."""

from __future__ import annotations

import ast
import re
import subprocess
from pathlib import Path

import pytest
import yaml

from kaguyadem import methods
from kaguyadem.errors import ConfigError, KaguyaDemError
from kaguyadem.workflow import check_stereo_params

ROOT = Path(__file__).resolve().parents[1]
MAX_MODULE_LINES = 600


def _tracked() -> list[Path]:
    out = subprocess.run(
        ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout
    return [ROOT / line for line in out.splitlines() if (ROOT / line).is_file()]


def _enums(node: object) -> list[list[str]]:
    """Every ``enum`` list under a schema node whose values look like method names."""
    found: list[list[str]] = []
    if isinstance(node, dict):
        for key, value in node.items():
            if key == "enum" and isinstance(value, list) and "none" in value:
                found.append(value)
            else:
                found += _enums(value)
    elif isinstance(node, list):
        for value in node:
            found += _enums(value)
    return found


def test_schema_method_enums_are_the_registry():
    schema = yaml.safe_load((ROOT / "config" / "schema.yaml").read_text())
    enums = _enums(schema)
    assert len(enums) >= 2  # methods and dem.methods
    for enum in enums:
        assert tuple(enum) == methods.METHODS


def test_train_method_sections_are_the_learned_methods():
    schema = yaml.safe_load((ROOT / "config" / "schema.yaml").read_text())
    train = schema["properties"]["train"]["properties"]
    assert set(train) - {"device"} == set(methods.LEARNED)


def test_models_package_uses_the_registry():
    from kaguyadem.learn import models

    assert models.METHODS == methods.METHODS
    assert tuple(models.LEARNED) == methods.LEARNED
    for name in methods.LEARNED:
        cls = models.model_class(name)
        assert cls.uses_table == methods.method(name).uses_table, name


def test_check_model_table_refuses_other_tables_unless_forced():
    meta = {"method": "unet", "tables": ["SF008S_A"]}
    methods.check_model_table(meta, "SF008S_A", "m")
    with pytest.raises(KaguyaDemError, match=r"^m: model unet was trained"):
        methods.check_model_table(meta, "DRV_S050", "m")
    methods.check_model_table(meta, "DRV_S050", "m", force=True)
    methods.check_model_table({"method": "unet_tablecond", "tables": ["SF008S_A"]}, "DRV_S050", "m")


@pytest.mark.parametrize(
    ("block", "message"),
    [
        ({"windw": 15}, r"^cfg\.yaml: stereo: unknown stereo parameter\(s\): windw"),
        ({"window": 4}, r"^cfg\.yaml: stereo: stereo parameter window must be an odd integer"),
        ({"window": "big"}, r"^cfg\.yaml: stereo: stereo parameter window has an invalid value"),
    ],
)
def test_stereo_block_is_checked_against_match_params(block, message):
    with pytest.raises(ConfigError, match=message):
        check_stereo_params(block, "cfg.yaml")


def test_stereo_block_typo_fails_the_dry_run(tmp_path):
    from conftest import run_snakemake

    cfg = tmp_path / "typo.yaml"
    cfg.write_text("stereo: {windw: 15}\n")
    out = run_snakemake(
        tmp_path, "-n", "--configfile", str(ROOT / "config" / "test.yaml"), str(cfg)
    )
    assert out.returncode != 0
    assert f"{cfg}: stereo: unknown stereo parameter(s): windw" in out.stdout + out.stderr


def test_no_module_is_over_the_size_limit():
    big = {
        str(p.relative_to(ROOT)): n
        for p in (ROOT / "kaguyadem").rglob("*.py")
        if (n := len(p.read_text().splitlines())) > MAX_MODULE_LINES
    }
    assert not big, big


RULE_MODULE = {
    "synth.smk": "synth",
    "select.smk": "select",
    "compress.smk": "compress",
    "disparity.smk": "disparity",
    "dequant.smk": "dequant",
    "tiles.smk": "tiles",
    "learn.smk": "learn",
    "dem.smk": "dem",
    "apply.smk": "apply",
    "report.smk": "report",
}


def test_each_rule_script_calls_the_stage_module_of_its_rule_file():
    seen = 0
    for smk, module in RULE_MODULE.items():
        text = (ROOT / "workflow" / "rules" / smk).read_text()
        for script in re.findall(r'"\.\./scripts/(\w+)\.py"', text):
            tree = ast.parse((ROOT / "workflow" / "scripts" / f"{script}.py").read_text())
            imports = [
                n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module
            ]
            stage = [m for m in imports if m.startswith("kaguyadem.stages")]
            assert stage == [f"kaguyadem.stages.{module}"], (smk, script, stage)
            seen += 1
    assert seen >= 20


# Repository paths a tracked file may name. Outputs of a run (results/, logs/, .snakemake/),
# the user's own files of the examples (my.yaml, mycluster)
# and paths inside the user's data are not checked.
_PATH = re.compile(
    r"(?<![\w./-])((?:\.agents|docs|config|kaguyadem|tests|workflow|benchmarks|profiles|envs|\.ci)"
    r"/[\w./-]*[\w])"
)


def test_no_tracked_file_names_a_path_the_repository_does_not_hold():
    missing = []
    for path in _tracked():
        if path.suffix not in {".py", ".md", ".yaml", ".yml", ".smk", ".rst", ".toml", ""}:
            continue
        if path.name == "Snakefile" or path.suffix:
            text = path.read_text(errors="replace")
        else:
            continue
        for match in _PATH.finditer(text):
            name = match.group(1).rstrip(".")
            if any(ch in name for ch in "*{}<>") or Path(name).name.startswith("my"):
                continue
            if not (ROOT / name).exists():
                missing.append(f"{path.relative_to(ROOT)}: {name}")
    assert not missing, "\n".join(missing)


@pytest.mark.parametrize(
    "module",
    ["compress", "disparity", "dequant", "tiles", "dem", "apply", "select", "synth", "report"],
)
def test_a_stage_module_imports_without_torch(module):
    """The many small jobs (compress, disparity, dequant, tile) must not pay torch's ~1.5 s
    import: torch is imported only inside the stages that run a network."""
    import sys

    code = f"import sys, kaguyadem.stages.{module}; print('torch' in sys.modules)"
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == "False"


@pytest.mark.parametrize(
    ("name", "n_scenes", "n_learned"),
    [("paper.yaml", 24, 4), ("reproduce.yaml", 12, 2)],  # paper: unet(s), diffusion, stereonet
)
def test_shipped_configs_pass_the_checks_and_plan(tmp_path, name, n_scenes, n_learned):
    """The configs the docs and the Slurm profile name pass the schema and every config check
    of common.smk, and plan their first stage (the pair selection is a checkpoint, so a dry
    run shows the synthesis jobs): a key renamed in the code cannot rot in them unseen."""
    from conftest import run_snakemake

    out = run_snakemake(
        tmp_path,
        "-n",
        "--configfile",
        str(ROOT / "config" / "config.yaml"),
        str(ROOT / "config" / name),
    )
    text = out.stdout + out.stderr
    assert out.returncode == 0, text[-2000:]
    counts = dict(re.findall(r"^(\w+)\s+(\d+)$", text, flags=re.MULTILINE))
    assert counts.get("synthesize") == str(n_scenes), text[-2000:]
    assert counts.get("select_pairs") == "1" and counts.get("train") == str(n_learned), counts
