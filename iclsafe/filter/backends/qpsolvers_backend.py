"""Any solver qpsolvers knows, called through ``qpsolvers.solve_problem`` each step."""

from __future__ import annotations

import warnings

import numpy as np

from ...exceptions import ConfigurationError
from .qp_backend import QPBackend


class QpsolversBackend(QPBackend):
    """A qpsolvers solver by name (``qpsolvers.available_solvers``); no state between calls.

    Solver chatter (accuracy notes, deprecations) is hidden unless ``show_warnings``: the
    result is checked against the rows instead.
    """

    def __init__(self, solver: str) -> None:
        import qpsolvers

        if solver not in qpsolvers.available_solvers:
            raise ConfigurationError(f"QP solver {solver!r} is not installed; available: {sorted(qpsolvers.available_solvers)}")
        self._qpsolvers = qpsolvers
        self.name = solver
        self.show_warnings = False

    def spawn(self) -> QpsolversBackend:
        other = QpsolversBackend(self.name)
        other.show_warnings = self.show_warnings
        return other

    def solve(self, q, G, b, lb, ub):  # type: ignore[no-untyped-def]
        problem = self._qpsolvers.Problem(self.P, q, G, b, lb=lb, ub=ub)
        with warnings.catch_warnings():
            if not self.show_warnings:
                warnings.simplefilter("ignore")
            solution = self._qpsolvers.solve_problem(problem, solver=self.name, verbose=False)
        if solution.found and solution.x is not None:
            return np.asarray(solution.x, dtype=float), "solved"
        return None, "not_found"
