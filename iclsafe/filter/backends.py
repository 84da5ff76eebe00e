"""QP back ends: a persistent PIQP solver (fast path) and any solver through qpsolvers."""

from __future__ import annotations

import warnings
from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ConfigurationError


class QPBackend(ABC):
    """Solves ``min 1/2 x^T P x + q^T x  s.t.  G x <= h, lb <= x <= ub`` of fixed size."""

    name: str

    @abstractmethod
    def solve(
        self,
        P: NDArray[np.float64],
        q: NDArray[np.float64],
        G: NDArray[np.float64],
        h: NDArray[np.float64],
        lb: NDArray[np.float64],
        ub: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64] | None, str]:
        """Return ``(x, status)``; ``x`` is ``None`` when no solution was found."""


class PersistentPiqp(QPBackend):
    """One ``piqp.DenseSolver`` set up once and updated in place at every call.

    ``P`` is taken from the first call (the safety QP keeps ``P = I``); later calls update
    ``q``, ``G``, ``h`` and the bounds (the trust region moves them every step).
    """

    name = "piqp"

    def __init__(self, eps_abs: float = 1e-9, eps_rel: float = 1e-10) -> None:
        import piqp

        self._piqp = piqp
        self._solver: piqp.DenseSolver | None = None
        self._eps = (eps_abs, eps_rel)
        self._G = np.zeros((0, 0), order="F")

    def _setup(self, P, q, G, h, lb, ub) -> None:  # type: ignore[no-untyped-def]
        solver = self._piqp.DenseSolver()
        solver.settings.verbose = False
        solver.settings.eps_abs, solver.settings.eps_rel = self._eps
        self._G = np.asfortranarray(G, dtype=float).copy()
        solver.setup(np.asfortranarray(P, dtype=float), q, None, None, self._G, None, h, lb, ub)
        self._solver = solver

    def solve(self, P, q, G, h, lb, ub):  # type: ignore[no-untyped-def]
        if self._solver is None or self._G.shape != G.shape:
            self._setup(P, q, G, h, lb, ub)
        else:
            self._G[:] = G
            self._solver.update(c=q, G=self._G, h_u=h, x_l=lb, x_u=ub)
        status = self._solver.solve()
        if status == self._piqp.PIQP_SOLVED:
            return self._solver.result.x.copy(), "solved"
        return None, status.name.removeprefix("PIQP_").lower()


class QpsolversBackend(QPBackend):
    """Any solver known to qpsolvers (``qpsolvers.available_solvers``), called per step."""

    def __init__(self, solver: str) -> None:
        import qpsolvers

        if solver not in qpsolvers.available_solvers:
            raise ConfigurationError(
                f"QP solver {solver!r} is not installed; available: {sorted(qpsolvers.available_solvers)}"
            )
        self._qpsolvers = qpsolvers
        self.name = solver
        self.show_warnings = False

    def solve(self, P, q, G, h, lb, ub):  # type: ignore[no-untyped-def]
        problem = self._qpsolvers.Problem(P, q, G, h, lb=lb, ub=ub)
        with warnings.catch_warnings():
            # Solver chatter (accuracy notes, deprecations) is not the filter's output: the
            # result is checked against the rows instead. Set warnings to "error" to see it.
            if not self.show_warnings:
                warnings.simplefilter("ignore")
            solution = self._qpsolvers.solve_problem(problem, solver=self.name, verbose=False)
        if solution.found and solution.x is not None:
            return np.asarray(solution.x, dtype=float), "solved"
        return None, "not_found"


def make_backend(solver: str) -> QPBackend:
    """``"piqp"`` gives the persistent fast path; any other name goes through qpsolvers.

    ``"qpsolvers:piqp"`` forces the qpsolvers route for PIQP (used to compare the two).
    """
    if solver == "piqp":
        return PersistentPiqp()
    return QpsolversBackend(solver.removeprefix("qpsolvers:"))
