"""Per-step arrays of a closed-loop run, whole or one chunk at a time.

The loop writes one row per physics step into a preallocated :class:`Trace`. For a run
whose trace is kept (``keep_trace``) the arrays hold every step; otherwise they hold one
chunk of ``chunk_steps`` rows that is handed to the sinks (recording, running
aggregates) and then reused, so memory does not grow with the run's length.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from ..filter import FilterResult

# float64 columns of one row besides the sized ones: time, theta_ub, lambda_min, solve_time.
_SCALAR_COLUMNS = 4
# bool columns: active, infeasible, fault, reset.
_FLAG_COLUMNS = 4


@dataclass
class Trace:
    """Everything recorded at each physics step, for the rows ``0..steps-1``.

    Row ``i`` is global step ``first_step + i``: the state measured at ``time[i]`` and
    what the controller did with it: the estimate and certificate it used, the barrier
    values at that state, the nominal and the applied input. ``steps`` says how many
    rows are written (fewer than the arrays hold if the run stopped early). A kept trace
    has ``first_step = 0`` and one row per step of the run.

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
        theta_true: ``(N, p)`` the true parameters during the step (they change only with a
            scheduled :class:`~iclsafe.simulation.TruthChange`; evaluation only). NaN where not
            written (then readers use the run's fixed truth).
        lambda_min: ``(N,)`` ``lambda_min(S)`` at the step.
        active, infeasible: ``(N,)`` booleans.
        fault: ``(N,)`` boolean: a fault was detected at the step (the filter reported
            one, or the estimator refused the step's data increment).
        reset: ``(N,)`` boolean: the estimator's self-check found the certificate false on
            this step's data and restarted it (the filter is robust from the next step).
        solve_time: ``(N,)`` QP wall time [s]; in a step run in a compiled chunk, the chunk's wall
            time per step (the whole step).
        first_step: Global step index of row 0.
        stage_seconds: Wall time of the loop by stage [s]: ``nominal`` (nominal model and
            controller), ``barrier_rows``, ``qp``, ``plant``, ``icl`` (regressor and update),
            ``trace``, ``compiled`` (the steps run as compiled chunks, every stage of them:
            :mod:`~iclsafe.simulation.compiled_chunk`), ``recording`` (all sinks: recording and
            running aggregates).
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
    fault: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))
    theta_true: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 0)))
    reset: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))
    steps: int = 0
    first_step: int = 0
    names: dict[str, tuple[str, ...]] = field(default_factory=dict)
    stage_seconds: dict[str, float] = field(default_factory=dict)

    @staticmethod
    def row_bytes(*, nq: int, nv: int, n_points: int, n_reference: int, m: int, d: int, p: int) -> int:
        """Memory of one row [bytes]."""
        floats = _SCALAR_COLUMNS + nq + nv + n_points + n_reference + 2 * m + 4 * d + 2 * p
        return 8 * floats + _FLAG_COLUMNS

    @classmethod
    def allocate(
        cls, n: int, *, nq: int, nv: int, n_points: int, n_reference: int, m: int, d: int, p: int,
        names: dict[str, tuple[str, ...]] | None = None,
    ) -> "Trace":
        """Arrays for ``n`` rows (zeros), ``steps = 0``."""
        z = np.zeros
        return cls(
            time=z(n), q=z((n, nq)), v=z((n, nv)), points=z((n, n_points)), reference=z((n, n_reference)),
            u_nom=z((n, m)), u=z((n, m)), h=z((n, d)), psi=z((n, d)), theta_con=z((n, d)), slack=z((n, d)),
            theta_hat=z((n, p)), theta_ub=z(n), lambda_min=z(n), active=z(n, dtype=bool),
            infeasible=z(n, dtype=bool), solve_time=z(n), fault=z(n, dtype=bool), theta_true=np.full((n, p), np.nan),
            reset=z(n, dtype=bool), names=dict(names or {}),
        )

    def record(
        self,
        row: int,
        q: NDArray[np.float64],
        v: NDArray[np.float64],
        reference: NDArray[np.float64],
        u_nom: NDArray[np.float64],
        u: NDArray[np.float64],
        result: FilterResult,
        theta_hat: NDArray[np.float64],
        theta_ub: float,
        lambda_min: float,
        theta_true: NDArray[np.float64],
    ) -> None:
        """Write row ``row``: the state measured, the inputs, the filter's outcome and the estimate it used.

        ``fault`` and ``reset`` are not touched (the loop sets them on the rare steps that have them);
        ``steps`` neither (the loop counts the rows it has written).
        """
        rows = result.rows
        self.q[row] = q
        self.v[row] = v
        self.points[row] = rows.y
        self.reference[row] = reference
        self.u_nom[row] = u_nom
        self.u[row] = u
        self.h[row] = rows.h
        self.psi[row] = rows.psi
        self.theta_con[row] = result.theta_con
        self.slack[row] = result.slack
        self.theta_hat[row] = theta_hat
        self.theta_ub[row] = theta_ub
        self.lambda_min[row] = lambda_min
        self.theta_true[row] = theta_true
        self.active[row] = result.active
        self.infeasible[row] = result.infeasible
        self.solve_time[row] = result.solve_time

    @property
    def capacity(self) -> int:
        """Rows the arrays hold."""
        return int(self.time.shape[0])

    def theta_error(self, theta_true: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
        """``||theta_true - theta_hat_k||`` for the written rows, shape ``(steps,)`` (default: the truth of each row)."""
        truth = self.theta_true[: self.steps] if theta_true is None else theta_true
        return np.linalg.norm(self.theta_hat[: self.steps] - truth, axis=1)

    def max_barrier(self) -> NDArray[np.float64]:
        """``max_i h_i`` at each written row, shape ``(steps,)``."""
        return self.h[: self.steps].max(axis=1)
