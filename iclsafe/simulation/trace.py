"""Per-step arrays of one closed-loop run (preallocated; the loop writes one row per step)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray


@dataclass
class Trace:
    """Everything recorded at each physics step ``k = 0..steps-1``.

    Row ``k`` holds the state measured at ``time[k]`` and what the controller did with
    it: the estimate and certificate it used, the barrier values at that state, the
    nominal and the applied input. Arrays are allocated for the whole run; ``steps``
    says how many rows are written (fewer if the run stopped early).

    Attributes:
        time: ``(N,)`` [s].
        q, v: ``(N, nq)``, ``(N, nv)``.
        points: ``(N, k_y)`` the barrier coordinates ``y`` of every barrier set, concatenated.
        reference: ``(N, k_r)`` the nominal controller's position reference.
        u_nom, u: ``(N, m)`` nominal and applied input.
        h, psi: ``(N, d)`` position-level barrier values and the row functions.
        theta_con: ``(N, d)`` the bound used on each row's uncertain term.
        slack: ``(N, d)`` slack each row needed (non-zero only on infeasible steps).
        theta_hat: ``(N, p)`` estimate used at the step.
        theta_ub: ``(N,)`` certificate at the step.
        lambda_min: ``(N,)`` ``lambda_min(S)`` at the step.
        active, infeasible: ``(N,)`` booleans.
        solve_time: ``(N,)`` QP wall time [s].
        stage_seconds: Wall time of the loop by stage [s]: ``nominal`` (nominal model and
            controller), ``barrier_rows``, ``qp``, ``plant``, ``icl`` (regressor and update),
            ``trace``, ``recording``.
    """

    time: NDArray[np.float64]
    q: NDArray[np.float64]
    v: NDArray[np.float64]
    points: NDArray[np.float64]
    reference: NDArray[np.float64]
    u_nom: NDArray[np.float64]
    u: NDArray[np.float64]
    h: NDArray[np.float64]
    psi: NDArray[np.float64]
    theta_con: NDArray[np.float64]
    slack: NDArray[np.float64]
    theta_hat: NDArray[np.float64]
    theta_ub: NDArray[np.float64]
    lambda_min: NDArray[np.float64]
    active: NDArray[np.bool_]
    infeasible: NDArray[np.bool_]
    solve_time: NDArray[np.float64]
    steps: int = 0
    names: dict[str, tuple[str, ...]] = field(default_factory=dict)
    stage_seconds: dict[str, float] = field(default_factory=dict)

    @classmethod
    def allocate(
        cls, n: int, *, nq: int, nv: int, n_points: int, n_reference: int, m: int, d: int, p: int,
        names: dict[str, tuple[str, ...]] | None = None,
    ) -> "Trace":
        z = np.zeros
        return cls(
            time=z(n), q=z((n, nq)), v=z((n, nv)), points=z((n, n_points)), reference=z((n, n_reference)),
            u_nom=z((n, m)), u=z((n, m)), h=z((n, d)), psi=z((n, d)), theta_con=z((n, d)), slack=z((n, d)),
            theta_hat=z((n, p)), theta_ub=z(n), lambda_min=z(n), active=z(n, dtype=bool),
            infeasible=z(n, dtype=bool), solve_time=z(n), names=dict(names or {}),
        )

    def theta_error(self, theta_true: NDArray[np.float64]) -> NDArray[np.float64]:
        """``||theta_true - theta_hat_k||`` for the written steps, shape ``(steps,)``."""
        return np.linalg.norm(self.theta_hat[: self.steps] - theta_true, axis=1)

    def max_barrier(self) -> NDArray[np.float64]:
        """``max_i h_i`` at each written step, shape ``(steps,)``."""
        return self.h[: self.steps].max(axis=1)
