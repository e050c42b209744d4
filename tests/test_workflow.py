"""The Snakemake workflow: config validation, the DAG, lint, and an end-to-end run."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
SNAKEMAKE = [sys.executable, "-m", "snakemake"]


def snakemake(workdir: Path, *args: str, configfile: Path | None = None, timeout: int = 900):
    cmd = [*SNAKEMAKE, "--snakefile", str(ROOT / "Snakefile"), "--directory", str(workdir)]
    cmd += ["--configfile", str(configfile or ROOT / "config" / "test.yaml"), *args]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env)


def _config(tmp_path: Path, **changes) -> Path:
    cfg = yaml.safe_load((ROOT / "config" / "test.yaml").read_text())
    for key, value in changes.items():
        section, _, sub = key.partition("__")
        if sub:
            cfg.setdefault(section, {})[sub] = value
        else:
            cfg[section] = value
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(cfg))
    return path


def test_default_config_dry_run(tmp_path):
    shutil.copytree(ROOT / "config", tmp_path / "config")
    out = snakemake(tmp_path, "-n", configfile=tmp_path / "config" / "config.yaml")
    assert out.returncode == 0, out.stderr[-2000:]
    assert "synthesize" in out.stdout and "select_pairs" in out.stdout


def test_lint_is_clean(tmp_path):
    out = subprocess.run([*SNAKEMAKE, "--lint"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0
    assert "Lints for" not in out.stdout + out.stderr, (out.stdout + out.stderr)[-3000:]


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"synthetic__n_pairs": "three"}, "synthetic/n_pairs"),
        ({"compression__tables": ["SF008S_A", "NOT_A_TABLE"]}, "unknown quantization table 'NOT_A_TABLE'"),
        ({"tiles__size": 60}, "tiles/size"),
        ({"split__by": "scene"}, "split/by"),
        ({"catalog": {"source": "folder", "folder": "/nonexistent/tc"}}, "catalog.folder"),
    ],
)
def test_bad_config_is_one_clear_line(tmp_path, changes, message):
    cfg = _config(tmp_path, **changes)
    out = snakemake(tmp_path, "-n", configfile=cfg)
    assert out.returncode != 0
    lines = [ln for ln in (out.stdout + out.stderr).splitlines() if message in ln]
    assert lines, (out.stdout + out.stderr)[-2000:]
    assert str(cfg) in lines[0]  # names the file
    assert not (tmp_path / "results").exists()
