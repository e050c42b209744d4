"""The conda env lists exactly the packages of pyproject.toml; every script rule uses it."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]


def _pip_deps(env_file: Path) -> list[str]:
    env = yaml.safe_load(env_file.read_text())
    for dep in env["dependencies"]:
        if isinstance(dep, dict) and "pip" in dep:
            return list(dep["pip"])
    return []


def test_envs_match_pyproject():
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    wanted = sorted(project["dependencies"])
    env_files = sorted((ROOT / "envs").glob("*.yaml"))
    assert env_files, "no conda env under envs/"
    for env_file in env_files:
        assert sorted(_pip_deps(env_file)) == wanted, env_file.name


def test_every_script_rule_has_an_existing_conda_env():
    n_rules = 0
    for smk in sorted((ROOT / "workflow" / "rules").glob("*.smk")):
        for block in re.split(r"\n(?=(?:rule|checkpoint) )", smk.read_text()):
            if "    script:" not in block:
                continue
            n_rules += 1
            env = re.search(r'conda:\s*\n\s*"([^"]+)"', block)
            assert env, f"{smk.name}: rule without conda: {block.splitlines()[0]}"
            assert (smk.parent / env.group(1)).resolve().is_file()
    assert n_rules >= 10
