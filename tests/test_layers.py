"""The library's layers: every import inside ``kaguyadem`` (in functions and ``TYPE_CHECKING``
blocks too) goes to the same package or down a layer, and the import graph has no cycle.

The layers, bottom-up (``docs/architecture.md`` says what each holds):

====  ==========================================================================
rank  packages and modules
====  ==========================================================================
0     ``errors``, ``constants``, ``methods``, ``smoothing``
1     ``io``, ``compression``
2     ``stereo``, ``dem``
3     ``scene``
4     ``dequant``, ``learn``
5     ``evaluate``
6     ``stages``, ``workflow``, ``runner``, ``console``
7     ``cli``
====  ==========================================================================
"""

from __future__ import annotations

import ast
import importlib
import pkgutil
from pathlib import Path

import pytest

import kaguyadem

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "kaguyadem"

RANK: dict[str, int] = {
    "errors": 0,
    "constants": 0,
    "methods": 0,
    "smoothing": 0,
    "io": 1,
    "compression": 1,
    "stereo": 2,
    "dem": 2,
    "scene": 3,
    "dequant": 4,
    "learn": 4,
    "evaluate": 5,
    "stages": 6,
    "workflow": 6,
    "runner": 6,
    "console": 6,
    "cli": 7,
}
MAX_TOP_LEVEL_MODULES = 15


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _modules() -> dict[str, Path]:
    return {_module_name(p): p for p in PACKAGE.rglob("*.py")}


def _imports(name: str, path: Path, modules: dict[str, Path]) -> set[str]:
    """The kaguyadem modules that ``name`` imports, anywhere in its file: ``from X import y``
    counts as an import of ``X.y`` when that is a module, else of ``X``."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names if a.name.split(".")[0] == "kaguyadem"}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] != "kaguyadem":
                continue
            for alias in node.names:
                sub = f"{target}.{alias.name}"
                found.add(sub if sub in modules else target)
    return found - {name}


def import_graph() -> dict[str, set[str]]:
    """Module -> the kaguyadem modules it imports (a module importing ``a.b.c`` also runs the
    ``__init__`` of ``a`` and ``a.b``; those edges are not added, so a package's ``__init__``
    does not make its subpackages depend on each other)."""
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def _domain(module: str) -> str:
    """The layer unit of a module: its top-level package or top-level module name."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else ""


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` as a list of modules, or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt) :] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def layer_violations(graph: dict[str, set[str]]) -> list[str]:
    """Imports that go up a layer or sideways into another package of the same layer (the
    foundation modules of rank 0 may import each other; the cycle check still holds them)."""
    bad = []
    for module, targets in graph.items():
        src = _domain(module)
        if not src:  # kaguyadem/__init__.py
            continue
        for target in targets:
            dst = _domain(target)
            if dst == src or not dst:
                continue
            if RANK[dst] > RANK[src] or (RANK[dst] == RANK[src] and RANK[src] > 0):
                bad.append(f"{module} (rank {RANK[src]}) imports {target} (rank {RANK[dst]})")
    return sorted(bad)


def test_every_package_and_top_level_module_has_a_rank():
    domains = {_domain(m) for m in _modules()} - {""}
    assert domains == set(RANK), domains ^ set(RANK)


def test_the_import_graph_has_no_cycle():
    assert find_cycle(import_graph()) is None, find_cycle(import_graph())


def test_no_import_goes_up_a_layer():
    assert layer_violations(import_graph()) == []


def test_the_checks_catch_a_cycle_and_an_upward_import():
    """The two checks on a made-up graph: they are not vacuous."""
    graph = {
        "kaguyadem.io.pds": {"kaguyadem.dem.height"},
        "kaguyadem.dem.height": {"kaguyadem.io.pds"},
    }
    assert find_cycle(graph) in (
        ["kaguyadem.dem.height", "kaguyadem.io.pds", "kaguyadem.dem.height"],
        ["kaguyadem.io.pds", "kaguyadem.dem.height", "kaguyadem.io.pds"],
    )
    assert layer_violations(graph) == [
        "kaguyadem.io.pds (rank 1) imports kaguyadem.dem.height (rank 2)"
    ]


def test_function_level_and_relative_imports_are_in_the_graph():
    graph = import_graph()
    # stages.dem imports kaguyadem.learn.infer inside a function, relatively
    assert "kaguyadem.learn.infer" in graph["kaguyadem.stages.dem"]
    # scene.products names SyntheticPair only for type checking
    assert "kaguyadem.scene.synth" in graph["kaguyadem.scene.products"]


def test_top_level_holds_few_modules():
    top = [p.name for p in PACKAGE.glob("*.py")]
    assert len(top) <= MAX_TOP_LEVEL_MODULES, top


@pytest.mark.parametrize(
    "package", sorted(d for d, r in RANK.items() if (PACKAGE / d / "__init__.py").is_file())
)
def test_each_package_says_what_it_holds_and_may_import(package):
    """Each package's docstring names every module of the package and its layer, and every
    ``name`` it lists under a module exists there."""
    mod = importlib.import_module(f"kaguyadem.{package}")
    doc = mod.__doc__ or ""
    assert "May import" in doc, package
    for info in pkgutil.iter_modules(mod.__path__):
        if not info.name.startswith("_"):
            assert f".{info.name}`" in doc or f"{info.name}.smk" in doc, (package, info.name)


def test_package_docstrings_name_only_existing_public_names():
    import re

    missing = []
    for package in RANK:
        init = PACKAGE / package / "__init__.py"
        if not init.is_file() or package in {"stages", "stereo"}:
            continue
        doc = importlib.import_module(f"kaguyadem.{package}").__doc__ or ""
        for item in re.split(r"\n- ", doc)[1:]:
            mods = re.findall(r":mod:`\.(\w+)`", item)
            names = re.findall(r"``(\w+)``", item)
            if not mods or not names:
                continue
            defined = set()
            for m in mods:
                defined |= set(vars(importlib.import_module(f"kaguyadem.{package}.{m}")))
            missing += [f"{package}: {n}" for n in names if n not in defined]
    assert not missing, missing


def test_the_package_itself_imports_nothing():
    assert _imports("kaguyadem", PACKAGE / "__init__.py", _modules()) == set()
    assert kaguyadem.__doc__


def test_stage_modules_do_not_import_each_other():
    """A rule's stage calls the library; what stages share is in ``stages._io``."""
    graph = import_graph()
    crossings = [
        f"{m} imports {t}"
        for m, targets in graph.items()
        if m.startswith("kaguyadem.stages.")
        for t in targets
        if t.startswith("kaguyadem.stages.") and t != "kaguyadem.stages._io"
    ]
    assert crossings == []
