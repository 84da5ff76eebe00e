"""Lower layers never import higher ones (the layering of the README's "Reading the code")."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "iclsafe"

# layer -> the packages it must never import (directly or lazily inside a function)
FORBIDDEN = {
    "barriers": {"dynamics", "control", "filter", "estimator", "plants", "simulation", "recording", "scenarios", "cli"},
    "parameters": {"barriers", "dynamics", "control", "filter", "estimator", "plants", "simulation", "recording", "scenarios", "cli"},
    "rows": {"barriers", "dynamics", "control", "filter", "estimator", "plants", "simulation", "recording", "scenarios", "cli"},
    "filter": {"dynamics", "plants", "simulation", "recording", "scenarios", "cli"},
    "estimator": {"filter", "plants", "simulation", "recording", "scenarios", "cli"},
    "simulation": {"recording", "scenarios", "cli"},
    "recording": {"scenarios", "plants", "cli"},
}


def imported_subpackages(path: Path) -> set[str]:
    """The ``iclsafe`` sub-packages a module imports, relative or absolute, at any depth of the file."""
    layer_depth = len(path.relative_to(PACKAGE).parts) - 1  # 1 for iclsafe/<layer>/<module>.py
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom):
            if node.level == 0 and node.module and node.module.startswith("iclsafe."):
                found.add(node.module.split(".")[1])
            elif node.level > layer_depth and node.module:
                found.add(node.module.split(".")[0])
            elif node.level > layer_depth:
                found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.Import):
            found.update(a.name.split(".")[1] for a in node.names if a.name.startswith("iclsafe."))
    return found


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_a_layer_does_not_import_the_layers_above_it(layer: str) -> None:
    modules = sorted((PACKAGE / layer).rglob("*.py"))
    assert modules, layer
    offenders = {str(m.relative_to(PACKAGE)): sorted(imported_subpackages(m) & FORBIDDEN[layer]) for m in modules}
    assert {k: v for k, v in offenders.items() if v} == {}


def test_the_import_scan_sees_relative_and_lazy_imports() -> None:
    """The scanner itself: a lazy ``from ..scenarios import X`` inside a function is found."""
    module = PACKAGE / "recording" / "recorder.py"
    assert "barriers" in imported_subpackages(module) and "simulation" in imported_subpackages(module)
    scenario = PACKAGE / "scenarios" / "scenario.py"
    assert {"plants", "recording", "simulation"} <= imported_subpackages(scenario)


def _module_imports(path: Path, name: str, modules: set[str]) -> set[str]:
    """The ``iclsafe`` modules ``name`` (at ``path``) imports, at any depth of the file: inside functions and under
    ``if TYPE_CHECKING:`` too (a module that names another in its annotations depends on it as well).
    ``from X import a`` is the module ``X.a`` if there is one, else ``X`` itself (its ``__init__``)."""
    is_package = path.name == "__init__.py"
    own = name.split(".")
    tree = ast.parse(path.read_text())
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                package = own if is_package else own[:-1]
                package = package[: len(package) - (node.level - 1)]
                target = ".".join(package + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            for alias in node.names:
                found.add(f"{target}.{alias.name}" if f"{target}.{alias.name}" in modules else target)
        elif isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
    return (found & modules) - {name}


def test_no_module_imports_itself_through_others() -> None:
    """The import graph of every ``iclsafe`` module (function-local and ``TYPE_CHECKING`` imports included) has no cycle."""
    modules: dict[str, Path] = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    graph = {name: _module_imports(path, name, set(modules)) for name, path in modules.items()}
    # every module on a cycle is in a strongly connected component of more than one module
    order: list[str] = []
    seen: set[str] = set()

    def visit(v: str, edges: dict[str, set[str]], out: list[str]) -> None:
        stack = [(v, iter(sorted(edges[v])))]
        seen.add(v)
        while stack:
            node, children = stack[-1]
            child = next(children, None)
            if child is None:
                stack.pop()
                out.append(node)
            elif child not in seen:
                seen.add(child)
                stack.append((child, iter(sorted(edges[child]))))

    for v in sorted(graph):
        if v not in seen:
            visit(v, graph, order)
    reverse: dict[str, set[str]] = {v: set() for v in graph}
    for v, targets in graph.items():
        for w in targets:
            reverse[w].add(v)
    seen.clear()
    cycles = []
    for v in reversed(order):
        if v not in seen:
            component: list[str] = []
            visit(v, reverse, component)
            if len(component) > 1:
                cycles.append(sorted(component))
    assert cycles == []
    assert "iclsafe.dynamics.euler_lagrange_rows" in graph["iclsafe.dynamics.euler_lagrange"]  # (the scan sees imports)
    assert "iclsafe.barriers" in graph["iclsafe.dynamics.euler_lagrange_rows"]
    assert "iclsafe.scenarios.scenario" in graph["iclsafe.figures"]  # (and the ones under TYPE_CHECKING)
