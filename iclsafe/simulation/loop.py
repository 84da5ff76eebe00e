"""The closed loop at the physics rate: measure, nominal, filter, apply, step, learn, record.

Lifecycle of :meth:`ClosedLoop.run`:

- **restartable**: every run starts fresh. It puts the plant back to the loop's initial
  state (the plant's state when the loop was built, or :meth:`ClosedLoop.set_initial_state`),
  resets the estimator (``theta_hat_0``, ``vartheta_bar``, no data) and, if it has a
  ``reset`` method, the safety filter; the clock starts at 0 and the controller is
  prepared again. Two runs of one loop give the same trajectory.
- **streamed**: rows go into a chunk buffer that is handed to the sinks (running
  aggregates, the recording) every ``chunk_steps`` and reused, so memory does not grow
  with the duration; ``keep_trace=True`` keeps every row instead.
- **every stop is an outcome**: a stop request (see :class:`StopRequest` and
  :func:`handle_signals`), a ``KeyboardInterrupt`` or an error ends the run at a step
  boundary; the rows so far are handed to the sinks, which are closed (a recording is
  then complete and verifiable), and :class:`LoopOutcome` says how it ended.
- **faults**: a fault reported by the filter (``FilterResult.fault``, when the filter
  has it) or a data increment the estimator refused marks the step in ``Trace.fault``
  and the run goes on; a non-finite measured state stops it (``FaultError``, raised by
  the plant's ``step``, or by the loop when the state's data increment was refused).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..barriers import BarrierSet, python_calls
from ..control import NominalController
from ..dynamics import ConstraintRows, Dynamics
from ..estimator import ICLEstimator, UpdateEvent, steps_in
from ..signals import stop_on_signals
from ..exceptions import ConfigurationError, FaultError, IclSafeError, ModelError, UnsafeInitialStateError
from ..filter import SafetyFilter
from ..plants import Plant
from ..resources import MEMORY_FRACTION, available_memory, size_text
from . import _chunk_kernel as _chunk
from .changes import TruthChange, schedule
from .compiled_chunk import MAX_CHUNK, CompiledRegressorSteps, CompiledSteps
from .summary import SERIES_DT
from .trace import Trace

DEFAULT_CHUNK_STEPS = 20_000
"""Rows per chunk handed to the sinks. Each chunk becomes one Rerun chunk per entity, and
the ``.rrd`` footer's manifest keeps ~1.4 kB per Rerun chunk in memory until the file is
closed: 5000-step chunks made an hour-long recording grow the process by ~25 MB, 20000
by ~6 MB. The buffer costs ~400 B per row (8 MB for the point mass)."""
_STAGES = ("nominal", "barrier_rows", "qp", "plant", "icl", "trace", "compiled", "recording")


class TraceSink(Protocol):
    """Receives the rows of a trace in chunks while the loop runs (e.g. a Rerun recorder, the running aggregates).

    ``write(trace, start, stop)`` gets rows ``[start, stop)`` of ``trace``; row ``i`` is
    global step ``trace.first_step + i``, and successive calls cover successive steps.
    ``close()`` is called once at the end of a run that ran at least one step; a sink may
    also have ``abort()``, called instead when no step ran (a recorder then leaves an
    existing file untouched).
    """

    def write(self, trace: Trace, start: int, stop: int) -> None: ...

    def close(self) -> None: ...


class InfeasibleHistory:
    """The infeasible steps of a run, for a stop message that says the QP was infeasible first.

    Args:
        names: Barrier names, in row order.
        dt: Physics step [s].
    """

    def __init__(self, names: Sequence[str], dt: float) -> None:
        self.names = tuple(names)
        self.dt = dt
        self.count = 0
        self.run_first = -1
        self.run_last = -2
        self.run_slack = np.zeros(len(self.names))

    def note(self, step: int, slack: NDArray[np.float64]) -> None:
        """Step ``step`` was infeasible, with this slack per row."""
        self.count += 1
        if step != self.run_last + 1:
            self.run_first = step
            self.run_slack[:] = 0.0
        self.run_last = step
        np.maximum(self.run_slack, slack, out=self.run_slack)

    def prefix(self) -> str:
        """"" if the QP was always feasible; else how many steps, the last run of them and its rows."""
        if not self.count:
            return ""
        rows = [name for name, s in zip(self.names, self.run_slack) if s > 0.0]
        return (
            f"the safety QP was infeasible on {self.count} step(s), the last run of them from t={self.run_first * self.dt:.4f} s "
            f"(step {self.run_first}) to t={self.run_last * self.dt:.4f} s, rows needing slack: {', '.join(rows) or 'none'}; then: "
        )


class StopRequest:
    """A request to end a run at the next step boundary, e.g. from a signal handler.

    Attributes:
        reason: Why (``"SIGTERM"``, ...), or ``None`` while no stop is requested.
        signal: The signal number that asked, if any.
        finalising: Set by the loop while it flushes and closes its sinks (signals are
            then only noted, so a second Ctrl-C cannot cut the recording short).
    """

    def __init__(self) -> None:
        self.reason: str | None = None
        self.signal: int | None = None
        self.finalising = False

    def request(self, reason: str, signum: int | None = None) -> None:
        """Ask the run to stop (the first request wins)."""
        if self.reason is None:
            self.reason = reason
            self.signal = signum

    def clear(self) -> None:
        self.reason = None
        self.signal = None
        self.finalising = False


handle_signals = stop_on_signals
"""SIGINT and SIGTERM ask a :class:`StopRequest` to end the run at the next step (:func:`iclsafe.signals.stop_on_signals`)."""


@dataclass
class LoopOutcome:
    """How one run of the loop went.

    Attributes:
        trace: Every row of the run if it was kept (``keep_trace=True``), else ``None``.
        steps: Steps that ran (rows handed to the sinks).
        requested_steps: Steps asked for.
        wall_time_s: Wall time of the loop, sinks included [s].
        status: ``"completed"``, ``"interrupted"`` (stop request or ``KeyboardInterrupt``)
            or ``"stopped"`` (an exception; ``error`` holds it).
        stop_reason: Why it ended early, or ``None``.
        first_fault: ``{"time": s, "step": k, "cause": str}`` of the first fault, or ``None``.
        error: The exception that ended the run (the caller re-raises it), or ``None``.
        sink_errors: Sinks that failed, by type name, with their error message.
        stage_seconds: Wall time by stage (see :class:`Trace`).
        certificate_resets: The estimator's self-check failures: ``{"time", "step", "residual",
            "threshold"}`` each (the certificate was false on that step's data; restarted).
        truth_changes: The changes of the true parameters that were applied:
            ``{"time", "step", "name", "value"}`` each.
        theta_true_final: The true parameters at the end, shape ``(p,)``.
        compiled_steps: Steps run in compiled chunks (:mod:`~iclsafe.simulation.compiled_chunk`); the
            others went through the per-step path.
    """

    trace: Trace | None
    steps: int
    requested_steps: int
    wall_time_s: float
    status: str
    stop_reason: str | None
    first_fault: dict[str, Any] | None
    error: BaseException | None = None
    sink_errors: dict[str, str] = field(default_factory=dict)
    stage_seconds: dict[str, float] = field(default_factory=dict)
    certificate_resets: list[dict[str, Any]] = field(default_factory=list)
    truth_changes: list[dict[str, Any]] = field(default_factory=list)
    theta_true_final: NDArray[np.float64] | None = None
    compiled_steps: int = 0


class _StopRequested(Exception):
    """Raised inside the loop when a :class:`StopRequest` is seen."""


class ClosedLoop:
    """One plant under a nominal controller, a safety filter and an ICL estimator.

    Every physics step ``k`` (time ``t_k = k dt``):

    1. measure ``(q_k, v_k)``; evaluate the nominal model there;
    2. ``u_nom`` from the nominal controller with ``theta_hat_k`` (or fixed ``nominal_theta``);
    3. barrier rows at ``x_k``; ``u_k`` from the safety QP with ``theta_hat_k, theta_UB_k``;
    4. apply ``u_k`` and step the plant;
    5. feed the step's data increment to the estimator (gives ``theta_hat_{k+1}``);
    6. write row ``k`` of the trace; every ``chunk_steps`` hand the new rows to the sinks.

    Args:
        plant: The simulated truth.
        dynamics: The controller's model of it.
        barrier_sets: The safe set, one row per barrier.
        controller: Nominal controller.
        estimator: ICL estimator.
        safety_filter: The QP filter.
        nominal_theta: Parameters for the nominal controller; ``None`` uses the
            current estimate (the default). The filter never sees this.
        initial_state: ``(q0, v0)`` every run starts from; ``None`` takes the plant's
            state now.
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
        initial_state: tuple[ArrayLike, ArrayLike] | None = None,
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
        if self.nominal_theta is not None and (
            self.nominal_theta.shape != (dynamics.n_theta,) or not np.isfinite(self.nominal_theta).all()
        ):
            raise ConfigurationError(
                f"nominal_theta must be finite with shape ({dynamics.n_theta},), got {self.nominal_theta.tolist()}"
            )
        self.row_builder = dynamics.bind(self.barrier_sets)
        self.barrier_names = self.row_builder.names
        truth0 = getattr(safety_filter, "theta_true", None)
        self._oracle_truth0 = None if truth0 is None else np.array(truth0, dtype=float)
        if initial_state is None:
            self._initial = plant.state()
        else:
            self.set_initial_state(*initial_state)
        self._sizes: dict[str, int] | None = None
        self.chunked = True
        """Run the steps as compiled chunks where every part of the loop has compiled code
        (:mod:`~iclsafe.simulation.compiled_chunk`; same numbers). ``False``: every step through the per-step path."""
        self.chunk_refusal = ""
        """Why the last run's steps were not compiled chunks (``""``: they were)."""

    def use_compiled(self, compiled: bool) -> None:
        """The rows and the filter's bookkeeping through their compiled kernels (default) or through their Python path
        (``False``: the path a barrier set, coordinate or parameter set of the user's own takes; same maths: the tests
        compare the two, the benchmark times both). The dynamics' and the estimator's steps are compiled either way
        (their one source runs as Python under ``NUMBA_DISABLE_JIT=1``)."""
        self.row_builder = self.dynamics.bind(self.barrier_sets, compiled=compiled)
        self.safety_filter.use_compiled(compiled)

    # ------------------------------------------------------------- lifecycle
    @property
    def initial_state(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(q0, v0)`` every run starts from (copies)."""
        return self._initial[0].copy(), self._initial[1].copy()

    def set_initial_state(self, q: ArrayLike, v: ArrayLike | None = None) -> None:
        """Start every later run from ``(q, v)`` (``v`` omitted: the current ``v0``'s shape, at rest).

        Raises:
            ConfigurationError: Wrong shape or not finite (from the plant's ``reset``).
        """
        q_arr = np.asarray(q, dtype=float)
        v_arr = np.zeros_like(self.plant.state()[1]) if v is None else np.asarray(v, dtype=float)
        self.plant.reset(q_arr, v_arr)  # validates shape and finiteness
        self._initial = (q_arr.copy(), v_arr.copy())

    def reset(self) -> None:
        """Back to the start: plant at the initial state (time 0), estimator and filter reset."""
        q0, v0 = self._initial
        self.plant.reset(q0.copy(), v0.copy())
        if self._oracle_truth0 is not None:  # an oracle filter that followed a truth change goes back too
            self.safety_filter.theta_true = self._oracle_truth0.copy()
        self.estimator.reset()
        reset_filter = getattr(self.safety_filter, "reset", None)
        if callable(reset_filter):
            reset_filter()

    def check_initial_state(self) -> None:
        """Check the start: finite, every ``h_i + margin <= 0`` and ``psi_i <= 0``, every row
        reachable by the inputs, and a nominal controller that fits the model.

        The plant must be at the initial state (:meth:`reset` puts it there; :meth:`run` does).

        Raises:
            ConfigurationError: The state, a barrier row or the nominal input there is not finite.
            UnsafeInitialStateError: The state is outside the safe set (names the barrier and value).
            ModelError: A barrier's row has no input coefficient (an under-actuated direction),
                or the nominal controller does not fit the model (its shapes).
        """
        q, v = self.plant.state()
        if not (np.isfinite(q).all() and np.isfinite(v).all()):
            raise ConfigurationError(f"the initial state must be finite, got q={q.tolist()}, v={v.tolist()}")
        self.dynamics.update(q, v, self.plant.time)
        rows = self.initial_rows()
        for label, values in (("h", rows.h), ("psi", rows.psi)):
            self._require_finite_rows(label, values, q)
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
                    f"barrier {name!r} has psi={psi:.6g} > 0 (psi = (h - h one step back)/dt + lambda h; start with psi_i <= 0, e.g. at rest)"
                )
        for label, values in (("a", rows.a), ("phi", rows.phi), ("c", rows.c)):
            self._require_finite_rows(label, values, q)
        input_size = np.linalg.norm(rows.a, axis=1)
        for name, size in zip(self.barrier_names, input_size):
            if size <= 1e-12 + 1e-9 * float(input_size.max()):
                raise ModelError(
                    f"barrier {name!r} cannot be influenced by the inputs at the initial state "
                    f"(its input row a = B^T Mbar^-1 dh is {rows.a[self.barrier_names.index(name)].tolist()}): "
                    "the filter could not keep it; actuate the joints it depends on, or start where its gradient "
                    "reaches an actuated direction"
                )
        reference_size = self._check_controller(q, v)
        self._sizes = {
            "nq": q.size, "nv": v.size, "n_points": rows.y.size, "n_reference": reference_size,
            "m": self.dynamics.n_inputs, "d": rows.h.size, "p": self.dynamics.n_theta,
        }

    def _require_finite_rows(self, label: str, values: NDArray[np.float64], q: NDArray[np.float64]) -> None:
        bad = ~np.isfinite(np.asarray(values, dtype=float).reshape(len(self.barrier_names), -1)).all(axis=1)
        if bad.any():
            name = self.barrier_names[int(np.flatnonzero(bad)[0])]
            raise ConfigurationError(
                f"barrier {name!r} is not finite at the initial state q={q.tolist()} ({label} = "
                f"{np.asarray(values)[int(np.flatnonzero(bad)[0])].tolist()}); check its definition"
            )

    def initial_rows(self) -> ConstraintRows:
        """The rows at the current state for the input held at the clipped zero (barrier values, ``psi``, input coefficients)."""
        filt = self.safety_filter
        hold = np.clip(np.zeros(filt.u_lower.size), filt.u_lower, filt.u_upper)
        est = self.estimator
        return self.row_builder.rows(filt.context(est.theta_hat, est.theta_ub), hold)

    def _check_controller(self, q: NDArray[np.float64], v: NDArray[np.float64]) -> int:
        """One nominal step at the initial state; returns the reference's size."""
        ctrl, dyn, m = self.controller, self.dynamics, self.dynamics.n_inputs
        theta = self.estimator.theta_hat if self.nominal_theta is None else self.nominal_theta
        where = f"the model (nq={q.size}, nv={v.size}, {m} inputs {list(dyn.input_names)})"
        try:
            ctrl.prepare(np.zeros(1))
            u_nom, ref = ctrl.compute(dyn, 0.0, q, v, theta, 0)
        except (ValueError, IndexError) as err:
            raise ModelError(
                f"the nominal controller {type(ctrl).__name__} does not fit {where}: {' '.join(str(err).split())}"
            ) from None
        u_nom, ref = np.asarray(u_nom), np.asarray(ref)
        if u_nom.shape != (m,):
            raise ModelError(f"the nominal controller {type(ctrl).__name__} gives an input of shape {u_nom.shape} for {where}")
        if ref.ndim != 1:
            raise ModelError(f"the nominal controller {type(ctrl).__name__} gives a reference of shape {ref.shape}; expected a vector")
        if not (np.isfinite(u_nom).all() and np.isfinite(ref).all()):
            raise ConfigurationError(
                f"the nominal controller gives a non-finite input {u_nom.tolist()} (reference {ref.tolist()}) at the initial state"
            )
        return int(ref.size)

    # ------------------------------------------------------------ estimates
    def memory_estimate(
        self, steps: int, *, keep_trace: bool, chunk_steps: int = DEFAULT_CHUNK_STEPS, summary: bool = True,
    ) -> int:
        """Bytes the run's per-step data will need: the trace (whole, or one chunk), the
        reference table of a chunk, and with ``summary`` the 0.1 s series of the summary's aggregates
        (array, list and JSON text; a scenario's run has them, the loop alone does not).

        Needs :meth:`check_initial_state` first (it measures the row sizes).
        """
        sizes = self.require_sizes()
        held = steps if keep_trace else min(steps, chunk_steps)
        table = min(steps, chunk_steps) * 8 * (1 + 3 * max(sizes["n_reference"], sizes["nq"]))
        per_bin = max(int(round(SERIES_DT / self.dynamics.dt)), 1)
        bins = -(-steps // per_bin) if summary else 0
        return held * Trace.row_bytes(**sizes) + table + bins * 64

    def require_sizes(self) -> dict[str, int]:
        """The trace's column sizes (the initial state checked and the loop reset on first use)."""
        if self._sizes is None:
            self.reset()
            self.check_initial_state()
        assert self._sizes is not None
        return self._sizes

    # ------------------------------------------------------------------ run
    def run(
        self,
        duration: float,
        *,
        sinks: Sequence[TraceSink] = (),
        keep_trace: bool = False,
        chunk_steps: int = DEFAULT_CHUNK_STEPS,
        stop: StopRequest | None = None,
        sink: TraceSink | None = None,
        reset: bool = True,
        changes: Sequence[TruthChange] = (),
    ) -> LoopOutcome:
        """Run for ``duration`` seconds from a fresh start (see the module docstring).

        Args:
            duration: Simulated time [s], a whole number of steps (Python or NumPy real, not bool).
            sinks: Receive the rows chunk by chunk, in this order (put the aggregates first).
            keep_trace: Keep every row (``LoopOutcome.trace``); otherwise only one chunk is held.
            chunk_steps: Rows per chunk.
            stop: Checked before every step; once it has a reason the run ends as "interrupted".
            sink: One more sink (kept for callers of the earlier signature).
            reset: Reset and check the start first (the default). ``False`` is for a caller
                that has just called :meth:`reset` and :meth:`check_initial_state` itself.
            changes: Changes of the true parameters, applied to the plant between steps
                (:class:`~iclsafe.simulation.TruthChange`; checked before the first step).

        Returns:
            How the run went. It does not raise for what happens after the first step: an
            exception there ends the run, is in ``LoopOutcome.error`` and is the caller's
            to re-raise; the sinks have been handed every row and closed before.

        Raises:
            ConfigurationError, UnsafeInitialStateError, ModelError: Before the first step
                (bad duration, bad start, a controller that does not fit); no sink is touched.
        """
        n = steps_in(duration, self.dynamics.dt, "duration")
        chunk_steps = checked_chunk_steps(chunk_steps)
        if reset or self._sizes is None:
            self.reset()
            self.check_initial_state()
        run = self._start(n, chunk_steps, keep_trace, changes)
        sinks_out = _Sinks([*sinks, *([sink] if sink is not None else [])], run.trace)
        stop_request = stop if stop is not None else StopRequest()
        ending: tuple[str, str | None, BaseException | None] = ("completed", None, None)
        start = time.perf_counter()
        try:
            self._drive(run, sinks_out, stop_request)
        except (_StopRequested, KeyboardInterrupt, Exception) as err:
            ending = self._ended_by(run, err, stop_request.reason)
        finally:
            stop_request.finalising = True
            try:
                ending = self._finish(run, sinks_out, ending)
            finally:
                stop_request.finalising = False
        return self._outcome(run, sinks_out, time.perf_counter() - start, *ending, keep_trace)

    def _ended_by(
        self, run: _Run, err: BaseException, stop_reason: str | None,
    ) -> tuple[str, str | None, BaseException | None]:
        """``(status, reason, error)`` of a run that ``err`` ended: a stop request or ``KeyboardInterrupt``
        ("interrupted"), an :class:`~iclsafe.exceptions.IclSafeError` or anything else ("stopped": a bug or an
        unexpected numerical error keeps what ran, then is the caller's to re-raise)."""
        if isinstance(err, _StopRequested):
            return "interrupted", stop_reason, None
        if isinstance(err, KeyboardInterrupt):
            return "interrupted", f"KeyboardInterrupt{f' ({err})' if str(err) else ''}", err
        if isinstance(err, IclSafeError):
            reason = " ".join(str(err).split())
            if isinstance(err, FaultError) and run.first_fault is None:
                run.first_fault = {"time": run.steps * run.dt, "step": run.steps, "cause": reason}
            return "stopped", reason, err
        return "stopped", _one_line(err), err

    def _finish(
        self, run: _Run, sinks: _Sinks, ending: tuple[str, str | None, BaseException | None],
    ) -> tuple[str, str | None, BaseException | None]:
        """Hand the sinks their last rows and close them; the ending, or a sink's failure if the run had none."""
        started = time.perf_counter_ns()
        failure = sinks.deliver(run.steps, finish=True)
        run.stages[-1] += time.perf_counter_ns() - started
        if failure is not None and ending[2] is None:
            return "stopped", _one_line(failure), failure
        return ending

    def _start(self, n: int, chunk_steps: int, keep_trace: bool, changes: Sequence[TruthChange]) -> _Run:
        """The bookkeeping of a run of ``n`` steps that starts now (the plant at the initial state)."""
        dyn, est, filt = self.dynamics, self.estimator, self.safety_filter
        truth = self.plant.true_theta()
        pending = schedule(changes, theta_names=dyn.theta_names, theta_true=truth, parameter_set=est.parameter_set, dt=dyn.dt, steps=n)
        names = {
            "barriers": self.barrier_names,
            "theta": tuple(dyn.theta_names),
            "inputs": tuple(dyn.input_names),
            "q": tuple(dyn.configuration_names()),
        }
        # (what the loop itself allocates: a scenario's run checked its sinks' memory before)
        need, have = self.memory_estimate(n, keep_trace=keep_trace, chunk_steps=chunk_steps, summary=False), available_memory()
        if have is not None and need > MEMORY_FRACTION * have:
            hint = " (keep_trace=False streams the trace instead)" if keep_trace else ""
            raise ConfigurationError(
                f"duration {n * dyn.dt:g} s ({n} steps) needs about {size_text(need)} of memory, more than "
                f"{MEMORY_FRACTION:.0%} of the {size_text(have)} available{hint}; choose a shorter duration"
            )
        trace = Trace.allocate(n if keep_trace else min(n, chunk_steps), **self.require_sizes(), names=names)
        oracle_truth = getattr(filt, "theta_true", None)
        q, v = self.plant.state()
        compiled, self.chunk_refusal = CompiledSteps.build(self, trace, truth) if self.chunked else (None, "chunked is off")
        return _Run(
            n=n, chunk_steps=chunk_steps, keep_trace=keep_trace, dt=dyn.dt, trace=trace,
            history=InfeasibleHistory(self.barrier_names, dyn.dt), truth=truth, pending=pending,
            fixed_theta=self.nominal_theta, transport=filt.needs_transport,
            # a nominal told the truth, and the oracle filter, follow the truth when it changes
            nominal_follows_truth=self.nominal_theta is not None and np.array_equal(self.nominal_theta, truth),
            filter_follows_truth=oracle_truth is not None and np.array_equal(oracle_truth, truth),
            q=q, v=v, compiled=compiled,
        )

    def _drive(self, run: _Run, sinks: _Sinks, stop: StopRequest) -> None:
        """The steps of a run, chunk by chunk; each full chunk goes to the sinks."""
        for c0 in range(0, run.n, run.chunk_steps):
            c1 = min(run.n, c0 + run.chunk_steps)
            base, clock = self._begin_chunk(run, c0, c1)
            i = 0
            while i < c1 - c0:
                if stop.reason is not None:
                    raise _StopRequested
                i += self._next_steps(run, c0, i, base, c1 - c0, clock)
            self._end_chunk(run, sinks)

    def _begin_chunk(self, run: _Run, c0: int, c1: int) -> tuple[int, list[float]]:
        """Set up the trace rows and the controller's reference for global steps ``[c0, c1)``: ``(base, clock)``, the
        trace row of step ``c0`` and the steps' times [s]."""
        T = run.trace
        base = c0 if run.keep_trace else 0
        if not run.keep_trace:
            T.first_step, T.steps = c0, 0
        times: NDArray[np.float64] = np.arange(c0, c1, dtype=np.float64) * run.dt
        T.time[base : base + c1 - c0] = times
        T.fault[base : base + c1 - c0] = False
        T.reset[base : base + c1 - c0] = False
        self.controller.prepare(times)
        return base, times.tolist()

    def _next_steps(self, run: _Run, c0: int, i: int, base: int, length: int, clock: list[float]) -> int:
        """Step ``i`` of the chunk that starts at global step ``c0`` (trace row ``base`` + ``i``), and as many after it
        as one compiled call takes before step ``length`` of the chunk: the truth change scheduled for it first, then
        compiled chunks where the loop has them, else the per-step path. Returns how many steps were done (>= 1)."""
        if run.pending and run.pending[0][0] == c0 + i:
            self._change_truth(run, c0 + i, clock[i])
        done = self._compiled_steps(run, c0, i, base, length, clock) if run.compiled is not None else 0
        if done:
            return done
        self._step(run, c0 + i, clock[i], i, base + i)
        run.trace.steps = base + i + 1
        run.steps = c0 + i + 1
        return 1

    def _end_chunk(self, run: _Run, sinks: _Sinks) -> None:
        """Hand the sinks the rows so far (a chunk is complete); raise what a sink raised."""
        started = time.perf_counter_ns()
        failure = sinks.deliver(run.steps)
        run.stages[-1] += time.perf_counter_ns() - started
        if failure is not None:
            raise failure

    def _step(self, run: _Run, k: int, t: float, i: int, row: int) -> None:
        """Physics step ``k`` at time ``t`` (step ``i`` of its chunk), written to trace row ``row``."""
        dyn, est, clock = self.dynamics, self.estimator, time.perf_counter_ns
        q, v = run.q, run.v
        t0 = clock()
        dyn.update(q, v, t)
        theta_hat, theta_ub, lambda_min = est.theta_hat, est.theta_ub, est.lambda_min
        u_nom, ref = self.controller.compute(dyn, t, q, v, theta_hat if run.fixed_theta is None else run.fixed_theta, i)
        t1 = clock()
        result = self.safety_filter(self.row_builder, u_nom, theta_hat, theta_ub, est.transported_set() if run.transport else None)
        t2 = clock()
        if result.infeasible:
            run.history.note(k, result.slack)
        try:
            u = self.plant.step(result.u)
        except ModelError as err:
            raise ModelError(run.history.prefix() + str(err)) from None
        q_next, v_next = self.plant.state()
        t3 = clock()
        event = est.update(*dyn.icl_increment(u, q_next, v_next))
        t4 = clock()
        run.trace.record(row, q, v, ref, u_nom, u, result, theta_hat, theta_ub, lambda_min, run.truth)
        if result.fault is not None or event.reset or not event.accepted:
            self._note_event(run, k, t, row, event, result.fault, q_next, v_next)
        run.q, run.v = q_next, v_next
        rows_ns = int(result.rows_time * 1e9)
        stages = run.stages  # nominal, barrier_rows, qp, plant, icl, trace (recording: the driver)
        stages[0] += t1 - t0
        stages[1] += rows_ns
        stages[2] += t2 - t1 - rows_ns
        stages[3] += t3 - t2
        stages[4] += t4 - t3
        stages[5] += clock() - t4

    def _compiled_steps(self, run: _Run, c0: int, i: int, base: int, length: int, clock: list[float]) -> int:
        """Steps from step ``i`` of the chunk that starts at global step ``c0`` as compiled chunks
        (:class:`~iclsafe.simulation.compiled_chunk.CompiledSteps`), up to the next scheduled truth change, the chunk's
        end or :data:`~iclsafe.simulation.compiled_chunk.MAX_CHUNK` steps; the step a compiled call hands back is
        finished here. Returns how many steps are done (0: the next step is the per-step path's)."""
        assert run.compiled is not None
        stop_at = min(length, i + MAX_CHUNK)
        if run.pending:
            stop_at = min(stop_at, run.pending[0][0] - c0)
        if stop_at <= i:
            return 0
        started = time.perf_counter_ns()
        done, code, z, start = run.compiled.advance(base + i, i, stop_at - i, run.truth, run.fixed_theta)
        run.stages[6] += time.perf_counter_ns() - started
        T = run.trace
        if done:
            T.solve_time[base + i : base + i + done] = (time.perf_counter_ns() - started) * 1e-9 / done
            run.compiled_steps += done
            T.steps = base + i + done
            run.steps = c0 + i + done
            run.q, run.v = self.plant.state()
        python_calls.raise_pending()  # (a barrier of the user's own raised in step c0 + i + done: the run stops there)
        k, row = c0 + i + done, base + i + done
        if code == _chunk.PLANT:  # the plant's check failed after step k: its error, as the per-step path gives it
            try:
                self.plant.check_step(start)  # type: ignore[attr-defined]
            except ModelError as err:
                raise ModelError(run.history.prefix() + str(err)) from None
            raise RuntimeError(f"a compiled step's plant check failed at step {k} and the plant's own did not")
        if code == _chunk.ESTIMATE:  # step k ran but for the estimator's update (a refused increment, a failed self-check)
            q_next, v_next = self.plant.state()
            event = self.estimator.update(run.compiled.increment_regressor(), z)
            if event.reset or not event.accepted:
                self._note_event(run, k, clock[i + done], row, event, None, q_next, v_next)
            run.q, run.v = q_next, v_next
            T.steps = row + 1
            run.steps = k + 1
            return done + 1
        return done

    def _change_truth(self, run: _Run, k: int, t: float) -> None:
        """Apply the changes of the true parameters scheduled for step ``k``."""
        now: list[tuple[int, float]] = []
        while run.pending and run.pending[0][0] == k:
            _, index, value = run.pending.pop(0)
            now.append((index, value))
            run.applied.append({"time": t, "step": k, "name": self.dynamics.theta_names[index], "value": value})
        self.plant.set_true_parameters(now)
        run.truth = self.plant.true_theta()
        if run.nominal_follows_truth:
            run.fixed_theta = run.truth.copy()
        if run.filter_follows_truth:
            self.safety_filter.theta_true = run.truth.copy()

    def _note_event(
        self,
        run: _Run,
        k: int,
        t: float,
        row: int,
        event: UpdateEvent,
        fault: str | None,
        q_next: NDArray[np.float64],
        v_next: NDArray[np.float64],
    ) -> None:
        """The rare path of a step: a certificate restart, a filter fault or a refused data increment.

        A non-finite state shows here too (its data increment is refused; plants also raise
        :class:`FaultError` for a non-finite state themselves): the run cannot go on from it.
        """
        T = run.trace
        if event.reset:
            T.reset[row] = True
            run.resets.append({"time": t, "step": k, "residual": event.reset_residual, "threshold": event.reset_threshold})
        if fault is None and event.accepted:
            return
        state_ok = math.isfinite(q_next @ q_next + v_next @ v_next)
        T.fault[row] = True
        if run.first_fault is None:
            if not state_ok:
                cause = f"non-finite measured state q={q_next.tolist()}, v={v_next.tolist()} after the step"
            elif fault is not None:
                cause = str(fault)
            else:
                cause = "non-finite ICL data increment (Y, z): skipped by the estimator"
            run.first_fault = {"time": t, "step": k, "cause": cause}
        if not state_ok:
            T.steps = row + 1
            run.steps = k + 1
            raise FaultError(
                f"non-finite measured state q={q_next.tolist()}, v={v_next.tolist()} after step {k} "
                f"(t={t:.4f} s): the run cannot go on from it"
            )

    def _outcome(
        self, run: _Run, sinks: _Sinks, wall: float, status: str, reason: str | None, error: BaseException | None, keep_trace: bool,
    ) -> LoopOutcome:
        stage_seconds = {name: ns * 1e-9 for name, ns in zip(_STAGES, run.stages)}
        run.trace.stage_seconds = stage_seconds
        return LoopOutcome(
            trace=run.trace if keep_trace else None,
            steps=run.steps,
            requested_steps=run.n,
            wall_time_s=wall,
            status=status,
            stop_reason=reason,
            first_fault=run.first_fault,
            error=error,
            certificate_resets=run.resets,
            truth_changes=run.applied,
            theta_true_final=run.truth.copy(),
            sink_errors=sinks.errors(),
            stage_seconds=stage_seconds,
            compiled_steps=run.compiled_steps,
        )


def checked_chunk_steps(chunk_steps: object) -> int:
    """``chunk_steps`` as an ``int``, or :class:`~iclsafe.exceptions.ConfigurationError` if it is not an integer >= 1."""
    if not (isinstance(chunk_steps, (int, np.integer)) and not isinstance(chunk_steps, bool) and chunk_steps >= 1):
        raise ConfigurationError(f"chunk_steps must be an integer >= 1, got {chunk_steps!r}")
    return int(chunk_steps)


def _one_line(err: BaseException) -> str:
    return f"{type(err).__name__}: {' '.join(str(err).split())}"


@dataclass
class _Run:
    """The bookkeeping of one run: what the driver and the step share (nothing else reads it)."""

    n: int  # steps asked for
    chunk_steps: int
    keep_trace: bool
    dt: float
    trace: Trace
    history: InfeasibleHistory
    truth: NDArray[np.float64]  # the true parameters now
    pending: list[tuple[int, int, float]]  # scheduled truth changes (step, parameter index, value)
    fixed_theta: NDArray[np.float64] | None  # the nominal controller's parameters (None: the estimate)
    transport: bool  # the filter wants the estimator's transported set
    nominal_follows_truth: bool
    filter_follows_truth: bool
    q: NDArray[np.float64]  # the state measured at the start of the next step
    v: NDArray[np.float64]
    steps: int = 0  # global: steps whose row is written
    first_fault: dict[str, Any] | None = None
    applied: list[dict[str, Any]] = field(default_factory=list)
    resets: list[dict[str, Any]] = field(default_factory=list)
    stages: list[int] = field(default_factory=lambda: [0] * len(_STAGES))  # [ns], in the order of _STAGES
    compiled: CompiledSteps | CompiledRegressorSteps | None = None  # the steps as compiled chunks, where the loop has them
    compiled_steps: int = 0  # steps completed inside compiled chunks


class _Sinks:
    """The sinks of a run: each gets its rows up to a step; one that fails gets nothing more."""

    def __init__(self, sinks: Sequence[TraceSink], trace: Trace) -> None:
        self.sinks = list(sinks)
        self.trace = trace
        self.done = [0] * len(self.sinks)  # global: steps handed to each sink
        self.broken: dict[int, str] = {}

    def deliver(self, upto: int, *, finish: bool = False) -> BaseException | None:
        """Hand each working sink its rows up to global step ``upto`` (and close it if ``finish``;
        a run with no step aborts it when it can). Returns the first failure, if any."""
        T = self.trace
        failure: BaseException | None = None
        for i, s in enumerate(self.sinks):
            if i in self.broken:
                continue
            try:
                if upto > self.done[i]:
                    s.write(T, self.done[i] - T.first_step, upto - T.first_step)
                    self.done[i] = upto
                if finish:
                    abort = getattr(s, "abort", None) if upto == 0 else None
                    (abort if callable(abort) else s.close)()
            except Exception as err:  # noqa: BLE001 - reported in the outcome
                self.broken[i] = _one_line(err)
                failure = failure or err
        return failure

    def errors(self) -> dict[str, str]:
        """The sinks that failed, by type name, with their error."""
        return {type(self.sinks[i]).__name__: message for i, message in self.broken.items()}
