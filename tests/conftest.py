"""Shared fixtures: one uninterrupted end-to-end run of config/test.yaml per session, and
two small synthetic uncompressed TC pairs (PDS3 products) for the CLI and stage tests."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from kaguyadem.scene import products

ROOT = Path(__file__).resolve().parents[1]
TEST_CONFIG = ROOT / "config" / "test.yaml"


def load_benchmark(name: str):
    """The module ``benchmarks/<name>.py`` (benchmarks are scripts, not a package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(
        f"bench_{name}", ROOT / "benchmarks" / f"{name}.py"
    )
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def subprocess_env() -> dict[str, str]:
    """The environment for a subprocess of a test: this checkout first on ``PYTHONPATH`` (so
    workflow jobs import the code under test, not another install), unbuffered output."""
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    return {**os.environ, "PYTHONPATH": path, "PYTHONUNBUFFERED": "1"}


def snakemake_cmd(workdir: Path, *args: str, configfile: Path | None = None) -> list[str]:
    """The command line of a Snakemake run of this workflow in ``workdir``."""
    return [
        sys.executable,
        "-m",
        "snakemake",
        "--snakefile",
        str(ROOT / "Snakefile"),
        "--directory",
        str(workdir),
        "--configfile",
        str(configfile or TEST_CONFIG),
        *args,
    ]


def run_snakemake(workdir: Path, *args: str, configfile: Path | None = None, timeout: int = 1200):
    return subprocess.run(
        snakemake_cmd(workdir, *args, configfile=configfile),
        capture_output=True,
        text=True,
        timeout=timeout,
        env=subprocess_env(),
    )


@pytest.fixture(scope="session")
def e2e_run(tmp_path_factory) -> Path:
    """The workflow on config/test.yaml, run to the end once (plus the HTML report)."""
    work = tmp_path_factory.mktemp("e2e")
    out = run_snakemake(work, "--cores", "2")
    assert out.returncode == 0, (out.stdout + out.stderr)[-4000:]
    rep = run_snakemake(work, "--cores", "1", "--report", str(work / "report.html"))
    assert rep.returncode == 0, (rep.stdout + rep.stderr)[-4000:]
    return work


@pytest.fixture(scope="session")
def tc_products(tmp_path_factory) -> dict[str, tuple[Path, Path]]:
    """Two small synthetic uncompressed pairs ``{"a": (tc1_lbl, tc2_lbl), "b": ...}``."""
    from kaguyadem.scene import synth

    root = tmp_path_factory.mktemp("products")
    out = {}
    for name, seed in (("a", 1), ("b", 2)):
        pair = synth.make_pair(
            seed,
            (128, 128),
            d0_px=5.5,
            target_mean_dn=900.0,
            incidence_deg=50.0,
            latitude=-40.0 + 30 * seed,
        )
        paths = products.write_pair(pair, root / name)
        out[name] = (paths["tc1_lbl"], paths["tc2_lbl"])
    return out


def pytest_collection_modifyitems(config, items):
    """Under pytest-xdist (``make test`` runs ``-n 2 --dist loadgroup``), the tests that share
    an expensive fixture run on one worker, so that it is made once: every user of the
    session's workflow run (``e2e_run``) in one group, the users of a module-scoped fixture
    (e.g. test_apply_all's archive run) in their module's group. Without xdist the marks do
    nothing."""
    for item in items:
        info = getattr(item, "_fixtureinfo", None)
        if info is None:
            continue
        if "e2e_run" in info.names_closure:
            item.add_marker(pytest.mark.xdist_group("e2e_run"))
            continue
        defs = info.name2fixturedefs
        if any(d[-1].scope == "module" for d in defs.values() if d):
            item.add_marker(pytest.mark.xdist_group(item.nodeid.split("::")[0]))
