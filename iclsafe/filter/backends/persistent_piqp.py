"""PIQP's dense solver, set up once and updated in place: the filter's fast path."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .qp_backend import QPBackend


class PersistentPiqp(QPBackend):
    """One ``piqp.DenseSolver`` per problem size, updated in place at every call.

    ``P`` comes from :meth:`setup`; each :meth:`solve` updates ``q``, ``G``, ``h`` and the
    bounds and re-solves warm. Tolerances ``eps_abs``, ``eps_rel`` are PIQP's.
    """

    name = "piqp"

    def __init__(self, eps_abs: float = 1e-9, eps_rel: float = 1e-10) -> None:
        import piqp

        self._piqp = piqp
        self._solver: piqp.DenseSolver | None = None
        self._eps = (eps_abs, eps_rel)
        self._G = np.zeros((0, 0), order="F")

    def setup(self, P: NDArray[np.float64]) -> None:
        super().setup(P)
        self._solver = None  # built on the first solve, when G's shape is known

    def spawn(self) -> PersistentPiqp:
        return PersistentPiqp(*self._eps)

    def _build(self, q: NDArray[np.float64], G: NDArray[np.float64], b: NDArray[np.float64], lb: NDArray[np.float64], ub: NDArray[np.float64]) -> None:
        solver = self._piqp.DenseSolver()
        solver.settings.verbose = False
        solver.settings.eps_abs, solver.settings.eps_rel = self._eps
        self._G = np.asfortranarray(G, dtype=float).copy()
        solver.setup(np.asfortranarray(self.P, dtype=float), q, None, None, self._G, None, b, lb, ub)
        self._solver = solver

    def solve(self, q, G, b, lb, ub):  # type: ignore[no-untyped-def]
        if self._solver is None or self._G.shape != G.shape:
            self._build(q, G, b, lb, ub)
        else:
            self._G[:] = G
            self._solver.update(c=q, G=self._G, h_u=b, x_l=lb, x_u=ub)
        assert self._solver is not None
        status = self._solver.solve()
        if status == self._piqp.PIQP_SOLVED:
            return self._solver.result.x.copy(), "solved"
        return None, status.name.removeprefix("PIQP_").lower()
