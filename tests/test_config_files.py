"""Which config files a run reads (issue 42): config/config.yaml from the workflow's own
folder under any ``--directory``, each ``--configfile`` merged over it, and errors that name
the file holding the offending key."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import ROOT, subprocess_env

from kaguyadem.workflow import config_error_keys, config_file_holding

DEFAULTS = ROOT / "config" / "config.yaml"


def _dry_run(workdir: Path, *configfiles: Path, cwd: Path) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "snakemake", "-n", "--snakefile", str(ROOT / "Snakefile"),
           "--directory", str(workdir)]  # fmt: skip
    for f in configfiles:
        cmd += ["--configfile", str(f)]
    return subprocess.run(
        cmd, capture_output=True, text=True, timeout=300, env=subprocess_env(), cwd=cwd
    )


def _job_stats(out: subprocess.CompletedProcess) -> dict[str, int]:
    assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]
    table = (out.stdout + out.stderr).split("Job stats:")[1].split("\n\n")[0]
    return {m[1]: int(m[2]) for m in re.finditer(r"(?m)^(\w+)\s+(\d+)$", table)}


def test_a_run_elsewhere_reads_the_defaults_and_the_overlay(tmp_path):
    overlay = tmp_path / "overlay.yaml"
    overlay.write_text("synthetic:\n  n_pairs: 2\n")  # one key
    elsewhere = _job_stats(_dry_run(tmp_path / "run", overlay, cwd=tmp_path))
    explicit = _job_stats(_dry_run(tmp_path / "run2", DEFAULTS, overlay, cwd=ROOT))
    assert elsewhere == explicit  # the same DAG
    # the merged settings: the overlay's n_pairs, config.yaml's textures (schema default: none)
    defaults = yaml.safe_load(DEFAULTS.read_text())
    textures = len(defaults["catalog"]["textures"]) * defaults["synthetic"]["texture_pairs"]
    assert textures > 0
    assert elsewhere["synthesize"] == 2 + textures


def test_a_bad_key_names_the_file_that_holds_it(tmp_path):
    bad = tmp_path / "mine.yaml"
    bad.write_text("synthetic:\n  n_pairs: 2\n  n_pairz: 3\n")
    out = _dry_run(tmp_path / "run", bad, cwd=tmp_path)
    assert out.returncode != 0
    lines = [ln for ln in (out.stdout + out.stderr).splitlines() if "invalid config" in ln]
    assert lines == [
        f"{bad}: invalid config at synthetic: Additional properties are not allowed "
        "('n_pairz' was unexpected)"
    ], (out.stdout + out.stderr)[-2000:]


def test_the_holder_is_the_last_file_that_sets_the_key(tmp_path):
    mine = tmp_path / "mine.yaml"
    mine.write_text("synthetic:\n  n_pairs: 2\n")
    files = [str(DEFAULTS), str(mine)]
    assert config_file_holding(files, ["synthetic", "n_pairs"]) == str(mine)
    assert config_file_holding(files, ["compression", "tables"]) == str(DEFAULTS)
    assert config_file_holding(files, ["no", "such"]) == str(mine)  # the last file
    assert config_error_keys("unknown quantization table 'X' in compression.tables; known") == [
        "compression",
        "tables",
    ]
    assert config_error_keys("stereo: unknown stereo parameter(s): windw") == ["stereo"]


@pytest.mark.parametrize(
    "overlay",
    sorted(
        p.name
        for p in (ROOT / "config").glob("*.yaml")
        if p.name not in ("config.yaml", "schema.yaml")
    ),
)
def test_every_shipped_overlay_is_valid_over_the_defaults(overlay):
    """Each config/*.yaml, merged over config/config.yaml as its header's command does, passes
    the schema and the cross-field checks (config/reproduce.yaml once stopped after the pair
    selection: config.yaml's texture test source was not a source of its texture-free run)."""
    from snakemake.utils import update_config, validate

    from kaguyadem.workflow import check_config

    config = yaml.safe_load(DEFAULTS.read_text())
    update_config(config, yaml.safe_load((ROOT / "config" / overlay).read_text()))
    validate(config, schema=str(ROOT / "config" / "schema.yaml"))
    settings = check_config(config, ROOT / "config" / overlay)
    assert settings.scenes or config["catalog"]["source"] != "synthetic"
    if not config["catalog"].get("textures"):
        assert settings.split_kwargs["texture_test_sources"] == []


def test_a_texture_test_source_not_in_the_run_is_refused_up_front(tmp_path):
    from snakemake.utils import update_config, validate

    from kaguyadem.errors import ConfigError
    from kaguyadem.workflow import check_config

    config = yaml.safe_load(DEFAULTS.read_text())
    update_config(config, {"split": {"texture_test_sources": ["no_such_source"]}})
    validate(config, schema=str(ROOT / "config" / "schema.yaml"))
    with pytest.raises(ConfigError, match="split.texture_test_sources names no_such_source"):
        check_config(config, tmp_path / "mine.yaml")
