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
    "filter": {"plants", "simulation", "recording", "scenarios", "cli"},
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
