"""The feasibility oracle for a closed loop, also on an older checkout that has none.

:func:`oracle_for` builds :class:`iclsafe.feasibility.FeasibilityOracle` for a loop's true model,
barrier sets and input limits; :func:`box_oracle_for` the box oracle (:mod:`iclsafe.box_feasibility`) of a scenario. On an older checkout of iclsafe (run with ``PYTHONPATH``) the
oracle module of this repository is loaded into it: it needs only MuJoCo, the barriers'
``value`` and the coordinates' positions, which every version has.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from typing import Any


def _oracle_class() -> Any:
    from iclsafe.barriers import Coordinates

    if not hasattr(Coordinates, "position"):  # older coordinates: y is the first of (y, J, Jdot)
        Coordinates.position = lambda self, model, data: self.evaluate(model, data)[0]  # type: ignore[attr-defined, method-assign]
    try:
        from iclsafe.feasibility import FeasibilityOracle

        return FeasibilityOracle
    except ImportError:
        pass
    path = Path(__file__).resolve().parents[1] / "iclsafe" / "feasibility.py"
    spec = importlib.util.spec_from_file_location("iclsafe.feasibility", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["iclsafe.feasibility"] = module
    spec.loader.exec_module(module)
    return module.FeasibilityOracle


def box_oracle_for(scenario: Any, *, samples: int = 4) -> Any:
    """:class:`iclsafe.box_feasibility.BoxFeasibilityOracle` of ``scenario`` (its truth, barriers, input box, Theta),
    on an older checkout loaded from this repository as :func:`oracle_for` loads the oracle."""
    _oracle_class()  # (iclsafe.feasibility, from this repository if the checkout has none)
    try:
        from iclsafe.box_feasibility import BoxFeasibilityOracle

        return BoxFeasibilityOracle.from_scenario(scenario, samples=samples)
    except ImportError:
        pass
    path = Path(__file__).resolve().parents[1] / "iclsafe" / "box_feasibility.py"
    spec = importlib.util.spec_from_file_location("iclsafe.box_feasibility", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["iclsafe.box_feasibility"] = module
    spec.loader.exec_module(module)
    return module.BoxFeasibilityOracle.from_scenario(scenario, samples=samples)


def oracle_for(loop: Any) -> Any:
    """The oracle of ``loop`` (a ``ClosedLoop`` on a MuJoCo plant): its true model, barriers and input box."""
    return _oracle_class()([loop.plant.model], loop.barrier_sets, loop.dynamics.u_lower, loop.dynamics.u_upper)
