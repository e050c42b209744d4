"""Install and packaging: licence, version, declared dependencies, cheap imports.

The supported install is pip into ``.venv`` (``make setup``); the conda environment of
``envs/`` is untested (docs/usage.md, "Install"; tests/test_envs.py only checks that it lists the
same packages).
"""

from __future__ import annotations

import ast
import re
import subprocess
import sys
import tomllib
from importlib.metadata import packages_distributions
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def _name(requirement: str) -> str:
    """Normalised distribution name of a PEP 508 requirement (``"snakemake[reports]>=9"``)."""
    name = re.match(r"[A-Za-z0-9._-]+", requirement).group(0)
    return re.sub(r"[-_.]+", "-", name).lower()


def _third_party_imports() -> dict[str, set[str]]:
    """Top-level module -> files of kaguyadem/ importing it (stdlib and relative excluded)."""
    found: dict[str, set[str]] = {}
    for path in sorted((ROOT / "kaguyadem").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            else:
                continue
            for name in names:
                top = name.split(".")[0]
                if top not in sys.stdlib_module_names and top != "kaguyadem":
                    found.setdefault(top, set()).add(path.relative_to(ROOT).as_posix())
    return found


def test_every_imported_package_is_declared():
    declared = {_name(r) for r in PROJECT["dependencies"]}
    distributions = packages_distributions()
    imports = _third_party_imports()
    assert {"numpy", "rasterio", "affine", "torch"} <= set(imports)  # the scan sees imports
    missing = {
        module: sorted(files)
        for module, files in imports.items()
        if not {_name(d) for d in distributions.get(module, [module])} & declared
    }
    assert not missing, f"imported but not in pyproject dependencies: {missing}"


def test_license_file_is_the_declared_mit_licence():
    text = (ROOT / "LICENSE").read_text()
    assert PROJECT["license"] == {"text": "MIT"}
    assert text.startswith("MIT License\n")
    assert "Copyright (c) 2026 kaguya-dem developers" in text
    assert 'THE SOFTWARE IS PROVIDED "AS IS"' in text


def test_version_option_prints_the_package_version():
    out = subprocess.run(
        [sys.executable, "-m", "kaguyadem.cli", "--version"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stdout.strip() == f"kaguyadem {PROJECT['version']}"


def test_library_glue_imports_no_heavy_package():
    # what every workflow job imports before its real work, and the CLI's parser
    code = (
        "import sys, kaguyadem, kaguyadem.runner, kaguyadem.dem, kaguyadem.io.geotiff, "
        "kaguyadem.io.preview, kaguyadem.console, kaguyadem.cli; "
        "heavy = ('cv2', 'matplotlib', 'torch', 'diffusers', 'rasterio', 'scipy', 'pandas'); "
        "print(','.join(m for m in heavy if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip() == ""
