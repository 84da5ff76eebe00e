"""The safety QP (eq. 20) as data, and what solving it gives."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from ..rows import ConstraintRows


@dataclass
class SafetyProblem:
    r"""One instance of the safety QP, in the form of ``qpsolvers.Problem``:

    .. math::
        \min_u \tfrac12 u^T P u + q^T u \quad\text{s.t.}\quad G u \le b,\ lb \le u \le ub,

    with ``P = W = diag(w)``, ``q = -W u_nom`` (so the cost is :math:`\tfrac12\|u - u_{nom}\|_W^2` up to a
    constant; ``w`` the filter's ``input_weight``, ones by default) and one row of ``G u <= b`` per
    barrier, **scaled** by the norm of its input coefficients: ``G_i = a_i / ||a_i||``, ``b_i =
    -(theta_con_i + c_i) / ||a_i||`` (eq. 16/20). The solver then sees rows of unit gradient whatever
    the model's units, and ``G u - b`` is the distance of ``u`` beyond each row (in the input's own
    units, whatever ``w``). A row with no input coefficient (``||a_i|| = 0``) is kept
    as ``0 u <= max(b_i, 0)``; if its ``b_i < 0`` it is violated whatever ``u`` (:attr:`unreachable`).
    ``lb, ub``: the actuator limits (the filter's own arrays, which a moving input box rewrites in place at the
    next step: copy them to keep a problem past its step).

    Attributes:
        P: Shape ``(m, m)``.
        q: Shape ``(m,)``.
        G: Shape ``(d, m)``, scaled rows.
        b: Shape ``(d,)``, scaled.
        lb, ub: Shape ``(m,)``.
        u_nom: The nominal input, shape ``(m,)``.
        theta_con: The bounds used on the uncertain terms, shape ``(d,)``.
        scale: ``||a_i||`` of each row (1 for rows without input coefficients), shape ``(d,)``.
        unreachable: Rows violated whatever the input, shape ``(d,)`` bool.
        rows: The rows the problem was built from.
        names: The rows' barrier names (for messages; may be empty).
        nominal_ok: Whether the box-clipped nominal input satisfies every row (the skip test),
            when the builder already knows it; ``None``: :meth:`SafetyFilter.solve` checks.
        a, c: The rows' first-order model in ``u`` that ``G`` and ``h`` scale, shape ``(d, m)`` and
            ``(d,)``: the rows' own ``a`` and ``c`` plus, where ``phi`` and ``c`` move with ``u``
            (:attr:`~iclsafe.dynamics.ConstraintRows.phi_u`, ``c_u``), the bound's slope along
            ``phi_u`` and ``c_u``; ``None``: the rows' own.
    """

    P: NDArray[np.float64]
    q: NDArray[np.float64]
    G: NDArray[np.float64]
    b: NDArray[np.float64]
    lb: NDArray[np.float64]
    ub: NDArray[np.float64]
    u_nom: NDArray[np.float64]
    theta_con: NDArray[np.float64]
    scale: NDArray[np.float64]
    unreachable: NDArray[np.bool_]
    rows: ConstraintRows
    names: tuple[str, ...] = ()
    nominal_ok: bool | None = None
    a: NDArray[np.float64] | None = None
    c: NDArray[np.float64] | None = None

    def excess(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        """``a_i^T u + theta_con_i + c_i`` per row, in the rows' own units: how far ``u`` is beyond each
        row (negative inside), shape ``(d,)``. Exact at the input the rows were built for (see
        :class:`~iclsafe.dynamics.ConstraintRows`), their first-order model elsewhere."""
        a = self.rows.a if self.a is None else self.a
        c = self.rows.c if self.c is None else self.c
        return a @ u + self.theta_con + c

    def tightened(self, backoff: NDArray[np.float64]) -> "SafetyProblem":
        """The same problem with every reachable scaled row asking ``backoff_i`` more (``G_i u <= b_i - backoff_i``)."""
        return replace(self, b=self.b - np.where(self.unreachable, 0.0, backoff), nominal_ok=None)

    def row_violation(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        """How far ``u`` is beyond each row, in the rows' own units: ``max(a_i^T u + theta_con_i + c_i, 0)``, shape ``(d,)``."""
        return np.maximum(self.G @ u - self.b, 0.0) * self.scale + np.where(self.unreachable, -self.b * self.scale, 0.0)

    def violation(self, u: NDArray[np.float64]) -> float:
        """Largest violation of a scaled row or a bound at ``u`` (0 when ``u`` is feasible)."""
        rows = float(np.max(self.G @ u - self.b, initial=0.0))
        bounds = float(max(np.max(self.lb - u, initial=0.0), np.max(u - self.ub, initial=0.0)))
        return max(rows, bounds, 0.0)


@dataclass(frozen=True)
class FilterResult:
    """What one call of the safety filter gives.

    Attributes:
        u: Safe input, shape ``(m,)``, within the actuator limits.
        theta_con: Bounds used on the uncertain terms, shape ``(d,)``.
        active: The filter changed the (limit-clipped) nominal input.
        infeasible: The QP had no solution; ``u`` is the relaxed QP's (or the fallback's) input.
        slack: How far the applied ``u`` is beyond each row, in the row's units, shape ``(d,)``
            (zeros when feasible).
        status: ``"nominal"`` (the clipped nominal satisfies every row, no solver call),
            ``"solved"``, ``"relaxed"`` (slack-relaxed QP), ``"fallback"`` (the solver failed
            on the relaxed QP too: least-violation input, computed without it), ``"restored"`` (no
            answer of the QPs passed the check of the rows built at it, an input inside their model
            did: :class:`~iclsafe.filter.SafetyFilter`'s step 4) or ``"unverified"`` (every QP was
            solved, but no answer passed that check).
        solve_time: Wall time of the filter [s].
        rows: The rows built at the applied input (barrier values, ``psi``, coordinates).
        fault: ``None``, or why this step could not use the filter's normal path (a
            non-finite estimate, certificate or row).
        linearisations: How many times the rows were built this step (0 for rows given directly).
        solves: How many QPs were solved this step.
        rows_time: The part of ``solve_time`` spent building rows [s] (0 for rows given directly).
    """

    u: NDArray[np.float64]
    theta_con: NDArray[np.float64]
    active: bool
    infeasible: bool
    slack: NDArray[np.float64]
    status: str
    solve_time: float
    rows: ConstraintRows
    fault: str | None = None
    linearisations: int = 0
    solves: int = 0
    rows_time: float = 0.0
