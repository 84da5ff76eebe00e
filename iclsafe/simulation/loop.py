"""The closed loop at the physics rate: measure, nominal, filter, apply, step, learn, record."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..barriers import BarrierSet
from ..control import NominalController
from ..dynamics import ConstraintRows, Dynamics
from ..estimator import ICLEstimator, steps_in
from ..exceptions import ConfigurationError, ModelError, UnsafeInitialStateError
from ..filter import SafetyFilter
from ..plants import Plant
from .trace import Trace


class TraceSink(Protocol):
    """Receives the rows of a trace in chunks while the loop runs (e.g. a Rerun recorder)."""

    def write(self, trace: Trace, start: int, stop: int) -> None: ...

    def close(self) -> None: ...


class ClosedLoop:
    """One plant under a nominal controller, a safety filter and an ICL estimator.

    Every physics step ``k`` (time ``t_k = k dt``):

    1. measure ``(q_k, v_k)``; evaluate the nominal model there;
    2. ``u_nom`` from the nominal controller with ``theta_hat_k`` (or fixed ``nominal_theta``);
    3. barrier rows at ``x_k``; ``u_k`` from the safety QP with ``theta_hat_k, theta_UB_k``;
    4. apply ``u_k`` and step the plant;
    5. feed the step's data increment to the estimator (gives ``theta_hat_{k+1}``);
    6. write row ``k`` of the trace; every ``chunk_steps`` hand the new rows to the sink.

    Args:
        plant: The simulated truth.
        dynamics: The controller's model of it.
        barrier_sets: The safe set, one row per barrier.
        controller: Nominal controller.
        estimator: ICL estimator.
        safety_filter: The QP filter.
        nominal_theta: Parameters for the nominal controller; ``None`` uses the
            current estimate (the default). The filter never sees this.
    """

    def __init__(
        self,
        plant: Plant,
        dynamics: Dynamics,
        barrier_sets: Sequence[BarrierSet],
        controller: NominalController,
        estimator: ICLEstimator,
        safety_filter: SafetyFilter,
        nominal_theta: ArrayLike | None = None,
    ) -> None:
        if abs(plant.dt - dynamics.dt) > 1e-15 or abs(estimator.dt - dynamics.dt) > 1e-15:
            raise ConfigurationError(
                f"plant, dynamics and estimator must share one step: got {plant.dt}, {dynamics.dt}, {estimator.dt} s"
            )
        if estimator.parameter_set.dim != dynamics.n_theta:
            raise ConfigurationError(
                f"the estimator has {estimator.parameter_set.dim} parameters, the dynamics {dynamics.n_theta} {list(dynamics.theta_names)}"
            )
        self.plant = plant
        self.dynamics = dynamics
        self.barrier_sets = tuple(barrier_sets)
        self.controller = controller
        self.estimator = estimator
        self.safety_filter = safety_filter
        self.nominal_theta = None if nominal_theta is None else np.asarray(nominal_theta, dtype=float)
        self.row_builder = dynamics.bind(self.barrier_sets)
        self.barrier_names = self.row_builder.names

    def check_initial_state(self) -> None:
        """Check the start: every ``h_i + margin <= 0`` and ``psi_i <= 0``, and every row reachable by the inputs.

        Raises:
            UnsafeInitialStateError: The state is outside the safe set (names the barrier and value).
            ModelError: A barrier's row has no input coefficient (an under-actuated direction).
        """
        q, v = self.plant.state()
        self.dynamics.update(q, v, self.plant.time)
        rows = self.initial_rows()
        margins = [s.margin for s in self.barrier_sets for _ in s.barriers]
        for name, h, psi, margin in zip(self.barrier_names, rows.h, rows.psi, margins):
            if h + margin > 0.0:
                if h <= 0.0:
                    raise UnsafeInitialStateError(
                        f"the initial state q={q.tolist()} is within the margin {margin:g} of barrier {name!r} "
                        f"(h={h:.6g}; the rows keep h <= -{margin:g})"
                    )
                raise UnsafeInitialStateError(
                    f"the initial state q={q.tolist()} is outside the safe set: barrier {name!r} has h={h:.6g} > 0 "
                    "(start where every h_i <= 0)"
                )
            if psi > 0.0:
                raise UnsafeInitialStateError(
                    f"the initial state q={q.tolist()}, v={v.tolist()} moves out of the safe set too fast: "
                    f"barrier {name!r} has psi=hdot+lambda*h={psi:.6g} > 0 (start with psi_i <= 0, e.g. at rest)"
                )
        input_size = np.linalg.norm(rows.a, axis=1)
        for name, size in zip(self.barrier_names, input_size):
            if size <= 1e-12 + 1e-9 * float(input_size.max()):
                raise ModelError(
                    f"barrier {name!r} cannot be influenced by the inputs at the initial state "
                    f"(its input row a = B^T Mbar^-1 dh is {rows.a[self.barrier_names.index(name)].tolist()}): "
                    "the filter could not keep it; actuate the joints it depends on, or start where its gradient "
                    "reaches an actuated direction"
                )

    def _infeasible_before(self, trace: Trace, k: int, infeasible_now: bool, slack_now: NDArray[np.float64]) -> str:
        """What the QP did before a stop at step ``k``: a prefix for the stop message ("" if it was always feasible)."""
        flags = np.append(trace.infeasible[:k], infeasible_now)
        if not flags.any():
            return ""
        last = int(np.flatnonzero(flags)[-1])
        first = last
        while first > 0 and flags[first - 1]:
            first -= 1
        slack = np.vstack([trace.slack[first:k], slack_now[None, :]]) if last == k else trace.slack[first : last + 1]
        rows = [name for name, s in zip(self.barrier_names, slack.max(axis=0)) if s > 0.0]
        dt = self.dynamics.dt
        return (
            f"the safety QP was infeasible on {int(flags.sum())} step(s), the last run of them from t={first * dt:.4f} s "
            f"(step {first}) to t={last * dt:.4f} s, rows needing slack: {', '.join(rows) or 'none'}; then: "
        )

    def initial_rows(self) -> ConstraintRows:
        """The rows at the current state for the input held at the clipped zero (barrier values, ``psi``, input coefficients)."""
        filt = self.safety_filter
        hold = np.clip(np.zeros(filt.u_lower.size), filt.u_lower, filt.u_upper)
        est = self.estimator
        return self.row_builder.rows(filt.context(est.theta_hat, est.theta_ub, hold, hold, hold))

    def run(self, duration: float, *, sink: TraceSink | None = None, chunk_steps: int = 5000) -> tuple[Trace, float]:
        """Run for ``duration`` seconds.

        Returns:
            The trace and the loop's wall time [s] (``Trace.stage_seconds`` splits it by
            stage). If the run stops early with an exception, the rows written so far
            are still handed to ``sink`` (and the sink closed) before it propagates.
        """
        dyn, plant = self.dynamics, self.plant
        n = steps_in(duration, dyn.dt, "duration")
        self.check_initial_state()
        est, filt, ctrl, builder = self.estimator, self.safety_filter, self.controller, self.row_builder
        dt = dyn.dt
        times = np.arange(n) * dt
        ctrl.prepare(times)
        q, v = plant.state()
        dyn.update(q, v, 0.0)
        rows0 = self.initial_rows()
        filt.reset()
        ref0 = ctrl.compute(dyn, 0.0, q, v, est.theta_hat, 0)[1]
        trace = Trace.allocate(
            n, nq=q.size, nv=v.size, n_points=rows0.y.size, n_reference=ref0.size, m=dyn.n_inputs,
            d=rows0.h.size, p=dyn.n_theta,
            names={
                "barriers": self.barrier_names,
                "theta": tuple(dyn.theta_names),
                "inputs": tuple(dyn.input_names),
                "q": tuple(dyn.configuration_names()),
            },
        )
        trace.time[:] = times
        fixed_theta = self.nominal_theta
        T = trace
        clock = time.perf_counter_ns
        stages = dict.fromkeys(("nominal", "barrier_rows", "qp", "plant", "icl", "trace", "recording"), 0)
        flushed = 0
        start = time.perf_counter()
        try:
            for k, t in enumerate(times.tolist()):
                c0 = clock()
                dyn.update(q, v, t)
                theta_hat = est.theta_hat
                theta_ub = est.theta_ub
                lambda_min = est.lambda_min
                u_nom, ref = ctrl.compute(dyn, t, q, v, theta_hat if fixed_theta is None else fixed_theta, k)
                c1 = clock()
                c2 = clock()
                result = filt(builder, u_nom, theta_hat, theta_ub)
                rows = result.rows
                c3 = clock()
                try:
                    u = plant.step(result.u)
                except ModelError as err:
                    raise ModelError(self._infeasible_before(T, k, result.infeasible, result.slack) + str(err)) from None
                q_next, v_next = plant.state()
                c4 = clock()
                Y, z = dyn.icl_increment(u, q_next, v_next)
                est.update(Y, z)
                c5 = clock()
                T.q[k] = q
                T.v[k] = v
                T.points[k] = rows.y
                T.reference[k] = ref
                T.u_nom[k] = u_nom
                T.u[k] = u
                T.h[k] = rows.h
                T.psi[k] = rows.psi
                T.theta_con[k] = result.theta_con
                T.slack[k] = result.slack
                T.theta_hat[k] = theta_hat
                T.theta_ub[k] = theta_ub
                T.lambda_min[k] = lambda_min
                T.active[k] = result.active
                T.infeasible[k] = result.infeasible
                T.solve_time[k] = result.solve_time
                T.steps = k + 1
                q, v = q_next, v_next
                c6 = clock()
                stages["nominal"] += c1 - c0
                stages["barrier_rows"] += c2 - c1
                stages["qp"] += c3 - c2
                stages["plant"] += c4 - c3
                stages["icl"] += c5 - c4
                stages["trace"] += c6 - c5
                if sink is not None and k + 1 - flushed >= chunk_steps:
                    sink.write(T, flushed, k + 1)
                    flushed = k + 1
                    stages["recording"] += clock() - c6
        finally:
            wall = time.perf_counter() - start
            if sink is not None:
                try:
                    c7 = clock()
                    if trace.steps > flushed:
                        sink.write(trace, flushed, trace.steps)
                    sink.close()
                    stages["recording"] += clock() - c7
                finally:
                    wall = time.perf_counter() - start
            trace.stage_seconds = {name: ns * 1e-9 for name, ns in stages.items()}
        return trace, wall
