r"""The safety filter: the QP of eq. 20 with one row per barrier.

.. math::
    u^* = \arg\min_u \|u - u_{nom}\|^2 \quad\text{s.t.}\quad
    a_i^T u \le -\theta_{con,i} - c_i\ \ \forall i, \qquad u_{lo} \le u \le u_{hi},

where ``theta_con_i`` bounds :math:`\phi_i^T\theta` per the filter's :class:`Mode`.

**No solution** (design section 4): the filter never applies ``u_nom`` silently and
never crashes mid-run. It solves the relaxed QP

.. math::
    \min_{u,\sigma\ge0} \tfrac12\|u - u_{nom}\|^2 + \rho(\tfrac12\|\sigma\|^2 + 1^T\sigma)
    \quad\text{s.t.}\quad a_i^T u - \sigma_i \le -\theta_{con,i} - c_i,\ u_{lo}\le u\le u_{hi},

applies that input, and reports the step as infeasible with the slack each row needed.
With ``on_infeasible="raise"`` it raises :class:`~iclsafe.exceptions.NoSolutionFound`.
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..dynamics import ConstraintRows
from ..exceptions import ConfigurationError, NoSolutionFound
from ..parameters import ParameterSet
from .backends import QPBackend, make_backend
from .problem import FilterResult, SafetyProblem
from .uncertainty import Mode, icl_bound, oracle_bound, robust_bound


class SafetyFilter:
    """Minimally modifies a nominal input so that every barrier row holds.

    Args:
        parameter_set: ``Theta``; its support function is the robust bound.
        u_lower, u_upper: Actuator limits, shape ``(m,)`` (``+-inf`` where unlimited).
        mode: ``"icl"`` (eq. 17), ``"robust"`` (eq. 13) or ``"oracle"``.
        theta_true: Required for ``oracle`` only (a reference, never deployable).
        solver: ``"piqp"`` (persistent solver updated in place) or any qpsolvers name.
        on_infeasible: ``"relax"`` (default, see module doc) or ``"raise"``.
        slack_penalty: ``rho`` of the relaxed QP.
        active_tolerance: ``u`` counts as changed when it differs from the clipped
            nominal by more than this times ``1 + ||u_nom||_inf`` (in any entry).
    """

    def __init__(
        self,
        parameter_set: ParameterSet,
        u_lower: ArrayLike,
        u_upper: ArrayLike,
        *,
        mode: str | Mode = Mode.ICL,
        theta_true: ArrayLike | None = None,
        solver: str = "piqp",
        on_infeasible: str = "relax",
        slack_penalty: float = 1e6,
        active_tolerance: float = 1e-6,
    ) -> None:
        self.mode = Mode.parse(mode)
        self.parameter_set = parameter_set
        self.u_lower = np.asarray(u_lower, dtype=float).copy()
        self.u_upper = np.asarray(u_upper, dtype=float).copy()
        if self.u_lower.shape != self.u_upper.shape or self.u_lower.ndim != 1:
            raise ConfigurationError(f"u_lower and u_upper must be vectors of one length, got {self.u_lower.shape} and {self.u_upper.shape}")
        if np.any(self.u_lower > self.u_upper):
            raise ConfigurationError(f"u_lower {self.u_lower.tolist()} exceeds u_upper {self.u_upper.tolist()}")
        if self.mode is Mode.ORACLE:
            if theta_true is None:
                raise ConfigurationError("mode 'oracle' needs theta_true (it is a reference that knows the parameters)")
            self.theta_true = np.asarray(theta_true, dtype=float)
            if self.theta_true.shape != (parameter_set.dim,):
                raise ConfigurationError(f"theta_true must have shape ({parameter_set.dim},), got {self.theta_true.shape}")
        else:
            self.theta_true = None
        if on_infeasible not in ("relax", "raise"):
            raise ConfigurationError(f"on_infeasible must be 'relax' or 'raise', got {on_infeasible!r}")
        if not (np.isfinite(slack_penalty) and slack_penalty > 0):
            raise ConfigurationError(f"slack_penalty must be positive, got {slack_penalty!r}")
        self.on_infeasible = on_infeasible
        self.slack_penalty = float(slack_penalty)
        self.active_tolerance = float(active_tolerance)
        self.solver = solver
        self._backend: QPBackend = make_backend(solver)
        self._relaxed_backend: QPBackend | None = None
        m = self.u_lower.size
        self._P = np.eye(m)

    # ----------------------------------------------------------------- build
    def bound(self, phi: NDArray[np.float64], theta_hat: NDArray[np.float64], theta_ub: float) -> NDArray[np.float64]:
        """``theta_con`` for each row, per the filter's mode; shape ``(d,)``."""
        if self.mode is Mode.ICL:
            return icl_bound(phi, self.parameter_set, theta_hat, theta_ub)
        if self.mode is Mode.ROBUST:
            return robust_bound(phi, self.parameter_set)
        return oracle_bound(phi, self.theta_true)  # type: ignore[arg-type]

    def build(
        self, rows: ConstraintRows, u_nom: NDArray[np.float64], theta_hat: NDArray[np.float64], theta_ub: float
    ) -> SafetyProblem:
        """The QP of eq. 20 for these rows and this nominal input."""
        theta_con = self.bound(rows.phi, theta_hat, theta_ub)
        return SafetyProblem(
            P=self._P,
            q=-u_nom,
            G=rows.a,
            h=-(theta_con + rows.c),  # the same vector __call__ passes to the solver
            lb=self.u_lower,
            ub=self.u_upper,
            u_nom=u_nom,
            theta_con=theta_con,
        )

    # ----------------------------------------------------------------- solve
    def solve(self, problem: SafetyProblem) -> FilterResult:
        """Solve ``problem``; fall back to the relaxed QP (or raise) when it has no solution.

        The limit-clipped nominal input minimises ``||u - u_nom||^2`` over the actuator box;
        when it also satisfies every row it is the QP's solution, and no solver is called.
        """
        return self._solve(problem.q, problem.G, problem.h, problem.u_nom, problem.theta_con, problem)

    def __call__(
        self, rows: ConstraintRows, u_nom: NDArray[np.float64], theta_hat: NDArray[np.float64], theta_ub: float
    ) -> FilterResult:
        """``solve(build(rows, u_nom, theta_hat, theta_ub))``, without building the problem object unless needed."""
        theta_con = self.bound(rows.phi, theta_hat, theta_ub)
        return self._solve(-u_nom, rows.a, -(theta_con + rows.c), u_nom, theta_con, None)

    def _solve(
        self,
        q: NDArray[np.float64],
        G: NDArray[np.float64],
        h: NDArray[np.float64],
        u_nom: NDArray[np.float64],
        theta_con: NDArray[np.float64],
        problem: SafetyProblem | None,
    ) -> FilterResult:
        start = time.perf_counter()
        lb, ub = self.u_lower, self.u_upper
        clipped = np.minimum(np.maximum(u_nom, lb), ub)
        if (G @ clipped <= h).all():
            return FilterResult(clipped, theta_con, False, False, np.zeros(h.size), "nominal", time.perf_counter() - start)
        x, status = self._backend.solve(self._P, q, G, h, lb, ub)
        if x is None:
            if problem is None:
                problem = SafetyProblem(self._P, q, G, h, lb, ub, u_nom, theta_con)
            if self.on_infeasible == "raise":
                raise NoSolutionFound(
                    problem,
                    status,
                    f"the safety QP has no solution (solver {self._backend.name}: {status}); "
                    f"rows G u <= h with G={G.tolist()}, h={h.tolist()} and bounds [{lb.tolist()}, {ub.tolist()}]",
                )
            u, slack = self._solve_relaxed(problem)
        else:
            u, slack = x, np.zeros(h.size)
        u = np.minimum(np.maximum(u, lb), ub)
        active = float(np.abs(u - clipped).max()) > self.active_tolerance * (1.0 + float(np.abs(u_nom).max()))
        return FilterResult(u, theta_con, active, x is None, slack, status, time.perf_counter() - start)

    def _solve_relaxed(self, problem: SafetyProblem) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        m, d = problem.q.size, problem.h.size
        rho = self.slack_penalty
        P = np.diag(np.concatenate([np.ones(m), np.full(d, rho)]))
        q = np.concatenate([problem.q, np.full(d, rho)])
        G = np.hstack([problem.G, -np.eye(d)])
        lb = np.concatenate([problem.lb, np.zeros(d)])
        ub = np.concatenate([problem.ub, np.full(d, np.inf)])
        if self._relaxed_backend is None:
            self._relaxed_backend = make_backend(self.solver)
        x, status = self._relaxed_backend.solve(P, q, G, problem.h, lb, ub)
        if x is None:
            # The relaxed QP is always feasible (take any u in the box and enough slack);
            # reaching here is a solver failure, reported as such.
            raise NoSolutionFound(problem, status, f"the relaxed safety QP failed in the solver ({status})")
        return x[:m], np.maximum(x[m:], 0.0)
