"""The safety QP (eq. 20) as data, and what solving it gives."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray


@dataclass
class SafetyProblem:
    r"""One instance of the safety QP, in the form of ``qpsolvers.Problem``:

    .. math::
        \min_u \tfrac12 u^T P u + q^T u \quad\text{s.t.}\quad G u \le h,\ lb \le u \le ub,

    with ``P = I``, ``q = -u_nom`` (so the cost is :math:`\tfrac12\|u - u_{nom}\|^2` up to a
    constant), one row of ``G u <= h`` per barrier: ``G_i = a_i``,
    ``h_i = -theta_con_i - c_i`` (eq. 16/20), and the actuator limits as bounds.

    Attributes:
        P: Shape ``(m, m)``.
        q: Shape ``(m,)``.
        G: Shape ``(d, m)``.
        h: Shape ``(d,)``.
        lb, ub: Shape ``(m,)``, ``+-inf`` where unlimited.
        u_nom: The nominal input, shape ``(m,)``.
        theta_con: The bounds used on the uncertain terms, shape ``(d,)``.
    """

    P: NDArray[np.float64]
    q: NDArray[np.float64]
    G: NDArray[np.float64]
    h: NDArray[np.float64]
    lb: NDArray[np.float64]
    ub: NDArray[np.float64]
    u_nom: NDArray[np.float64]
    theta_con: NDArray[np.float64]

    def violation(self, u: NDArray[np.float64]) -> float:
        """Largest violation of a row or a bound at ``u`` (0 when ``u`` is feasible)."""
        rows = float(np.max(self.G @ u - self.h, initial=0.0))
        bounds = float(max(np.max(self.lb - u, initial=0.0), np.max(u - self.ub, initial=0.0)))
        return max(rows, bounds, 0.0)

    def to_qpsolvers(self):  # type: ignore[no-untyped-def]
        """The same problem as a ``qpsolvers.Problem``."""
        import qpsolvers

        return qpsolvers.Problem(self.P, self.q, self.G, self.h, lb=self.lb, ub=self.ub)


class FilterResult(NamedTuple):
    """What one call of the safety filter gives.

    Attributes:
        u: Safe input, shape ``(m,)``, within the actuator limits.
        theta_con: Bounds used on the uncertain terms, shape ``(d,)``.
        active: The filter changed the (limit-clipped) nominal input.
        infeasible: The QP had no solution; ``u`` solves the relaxed QP.
        slack: Slack each barrier row needed, shape ``(d,)`` (zeros when feasible).
        status: The solver's status name.
        solve_time: Wall time of the solve [s].
    """

    u: NDArray[np.float64]
    theta_con: NDArray[np.float64]
    active: bool
    infeasible: bool
    slack: NDArray[np.float64]
    status: str
    solve_time: float
