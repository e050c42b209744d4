"""Checks of profiles/slurm and profiles/slurm-dbd that need no Slurm (run by plain pytest)."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
PROFILE = REPO / "profiles" / "slurm" / "config.yaml"
PROFILE_DBD = REPO / "profiles" / "slurm-dbd" / "config.yaml"
ACTIONS = ("script:", "shell:", "run:", "notebook:", "wrapper:")


def load(path: Path) -> dict:
    """Return a profile's YAML mapping."""
    return yaml.safe_load(path.read_text())


def workflow_rules() -> dict[str, bool]:
    """Map each rule/checkpoint name of the workflow to whether it runs something."""
    sources = [REPO / "Snakefile", *sorted((REPO / "workflow" / "rules").glob("*.smk"))]
    rules: dict[str, bool] = {}
    for source in sources:
        if not source.is_file():
            continue
        # split at top-level rule/checkpoint headers; each block runs to the next header
        blocks = re.split(r"^(?:rule|checkpoint)\s+(\w+)\s*:", source.read_text(), flags=re.M)
        for name, body in zip(blocks[1::2], blocks[2::2], strict=True):
            body = re.split(r"^\S", body, maxsplit=1, flags=re.M)[0]  # up to the next top level
            rules[name] = any(re.search(rf"^\s+{a}", body, flags=re.M) for a in ACTIONS)
    return rules


def test_dbd_profile_differs_only_in_status_command():
    slurm, dbd = load(PROFILE), load(PROFILE_DBD)
    assert slurm.pop("slurm-status-command") == "squeue"
    assert dbd.pop("slurm-status-command") == "sacct"
    assert slurm == dbd


def test_profile_basics():
    profile = load(PROFILE)
    assert profile["executor"] == "slurm"
    assert profile["rerun-incomplete"] is True
    assert profile["retries"] >= 1 and profile["jobs"] >= 1 and profile["latency-wait"] >= 5
    assert {"mem_mb", "runtime"} <= set(profile["default-resources"])
    # squeue only sees finished jobs for MinJobAge (default 300 s); the plugin needs
    # MinJobAge >= 3x the first check interval
    assert 3 * profile["slurm-init-seconds-before-status-checks"] <= 300


def test_train_requests_one_gpu_and_nothing_else_does_twice():
    resources = load(PROFILE)["set-resources"]
    train = resources["train"]
    assert train.get("gpu") == 1 or train.get("gres") == "gpu:1"
    for rule, values in resources.items():
        assert not ("gpu" in values and "gres" in values), rule


@pytest.mark.skipif(not (REPO / "Snakefile").is_file(), reason="workflow not present")
def test_set_resources_match_the_workflow_rules():
    rules = workflow_rules()
    resources = load(PROFILE)["set-resources"]
    unknown = sorted(set(resources) - set(rules))
    assert not unknown, f"profile names rules the workflow does not have: {unknown}"
    missing = sorted(name for name, runs in rules.items() if runs and name not in resources)
    assert not missing, f"rules without set-resources in the profile: {missing}"
    for rule, values in resources.items():
        assert isinstance(values.get("mem_mb"), int) and values["mem_mb"] > 0, rule
        assert isinstance(values.get("runtime"), int) and values["runtime"] > 0, rule


@pytest.mark.slow
@pytest.mark.skipif(
    importlib.util.find_spec("snakemake_executor_plugin_slurm") is None
    or not (REPO / "config" / "test.yaml").is_file(),
    reason="needs snakemake-executor-plugin-slurm (pip install -e '.[slurm]') and the workflow",
)
def test_snakemake_accepts_the_profiles(tmp_path):
    """A dry run through each profile: option names and resources must parse."""
    snakemake = Path(sys.executable).with_name("snakemake")
    for profile in (PROFILE.parent, PROFILE_DBD.parent):
        result = subprocess.run(
            [str(snakemake), "-n", "--workflow-profile", str(profile), "--snakefile",
             str(REPO / "Snakefile"), "--configfile", str(REPO / "config" / "test.yaml"),
             "--directory", str(tmp_path)],
            capture_output=True, text=True, timeout=300, cwd=REPO,
        )  # fmt: skip
        assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
        train_lines = re.findall(r"rule train:(?:\n    .*)*", result.stdout)
        assert train_lines and all("gpu=1" in block for block in train_lines)
