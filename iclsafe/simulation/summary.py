"""The run summary every demo prints and writes as JSON, and the running aggregates it is built from.

The summary is reduced while the run goes: :class:`RunAggregates` is a trace sink that
takes each chunk of rows as the loop hands it over (NumPy over the chunk, nothing per
step), so it needs no whole-run trace and its memory grows only with the 0.1 s series.
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ConfigurationError
from ..files import check_output_path, finite_or_none, write_json  # noqa: F401 - re-exported (their home before they moved)
from .trace import Trace

SERIES_DT = 0.1  # [s] bin width of max_barrier_series
STATUSES = ("completed", "interrupted", "stopped")
NO_STEPS = "no step ran"


class BinnedMax:
    """The max of a per-step series over bins of ``per_bin`` steps, fed chunk by chunk (8 bytes per bin).

    Args:
        per_bin: Steps per bin.
    """

    def __init__(self, per_bin: int) -> None:
        self.per_bin = per_bin
        self._bins = array("d")
        self._open = math.nan  # max of the bin the last chunk ended in (NaN: none open)

    def add(self, first: int, values: NDArray[np.float64]) -> None:
        """Values of steps ``first, first + 1, ...``; they must follow the steps seen so far."""
        per_bin, i = self.per_bin, 0
        offset = first % per_bin
        if offset:  # finish the bin the previous chunk left open
            i = min(per_bin - offset, values.size)
            self._open = float(np.fmax(self._open, np.fmax.reduce(values[:i])))
            if offset + i < per_bin:
                return
            self._bins.append(self._open)
            self._open = math.nan
        whole = (values.size - i) // per_bin
        if whole:
            self._bins.frombytes(np.fmax.reduce(values[i : i + whole * per_bin].reshape(whole, per_bin), axis=1).tobytes())
        rest = values[i + whole * per_bin :]
        if rest.size:
            self._open = float(np.fmax.reduce(rest))

    def values(self) -> list[float]:
        """The bins so far (the last one partial if the steps end inside it)."""
        out = self._bins.tolist()
        if not math.isnan(self._open):
            out.append(self._open)
        return out


class RunAggregates:
    """Running reductions of a trace, fed chunk by chunk (a :class:`~iclsafe.simulation.TraceSink`).

    Equal, value for value, to reducing the whole trace at once (tested): maxima,
    counts and the 0.1 s bins are exact whatever the chunk boundaries.

    Args:
        dt: Physics step [s].
        theta_true: True parameters, shape ``(p,)`` (for the estimation error only).

    Attributes:
        steps: Rows seen.
        max_barrier: Max over the rows and barriers of ``h_i`` (``-inf`` before any row;
            non-finite ``h`` are ignored, they are faults counted by the loop).
        barrier_violation_steps, bound_violation_steps, infeasible_steps, active_steps,
        fault_steps: Rows with any ``h_i > 0``, with ``||theta_tilde|| > theta_UB``, with an
            infeasible QP, with the filter active, with a fault.
        theta_hat_initial: ``theta_hat`` of row 0 (``None`` before any row).
        theta_error_initial: ``||theta_true - theta_hat||`` at row 0.
        first_violation_step, first_infeasible_step: The first step with some ``h_i > 0``, and the
            first infeasible step (``None`` while there is none).
        violation_rows, infeasible_rows: Per barrier row, whether it had ``h_i > 0`` on some step,
            and whether it needed slack on some infeasible step (``None`` before any row).
        barrier_names: The rows' names (from the trace), or ``None`` if the trace has none.
    """

    def __init__(self, dt: float, theta_true: ArrayLike) -> None:
        self.dt = float(dt)
        self.theta_true = np.asarray(theta_true, dtype=float)
        self.per_bin = max(int(round(SERIES_DT / self.dt)), 1)
        self.steps = 0
        self.max_barrier = -math.inf
        self.barrier_violation_steps = 0
        self.bound_violation_steps = 0
        self.infeasible_steps = 0
        self.active_steps = 0
        self.fault_steps = 0
        self.theta_hat_initial: NDArray[np.float64] | None = None
        self.theta_error_initial: float | None = None
        self.first_violation_step: int | None = None
        self.first_infeasible_step: int | None = None
        self.violation_rows: NDArray[np.bool_] | None = None
        self.infeasible_rows: NDArray[np.bool_] | None = None
        self.barrier_names: tuple[str, ...] | None = None
        self._barrier_bins = BinnedMax(self.per_bin)
        self._lambda_bins = BinnedMax(self.per_bin)

    def write(self, trace: Trace, start: int, stop: int) -> None:
        """Reduce rows ``[start, stop)`` of ``trace``; they must follow the rows seen so far."""
        if stop <= start:
            return
        first = trace.first_step + start
        if first != self.steps:
            raise ConfigurationError(f"aggregates got rows from step {first}, expected step {self.steps} (chunks must be contiguous)")
        sl = slice(start, stop)
        h = trace.h[sl]
        hmax = np.fmax.reduce(h, axis=1) if h.shape[1] else np.full(stop - start, -math.inf)
        truth = trace.theta_true[sl] if trace.theta_true.shape[0] else np.full_like(trace.theta_hat[sl], np.nan)
        truth = np.where(np.isnan(truth), self.theta_true, truth)  # rows without a recorded truth: the run's
        error = np.linalg.norm(trace.theta_hat[sl] - truth, axis=1)
        if self.steps == 0:
            self.theta_hat_initial = trace.theta_hat[start].copy()
            self.theta_error_initial = float(error[0])
        self.max_barrier = float(np.fmax(self.max_barrier, np.fmax.reduce(hmax)))
        violated = hmax > 0.0
        infeasible = trace.infeasible[sl]
        self._note_rows(trace, first, sl, violated, infeasible)
        self.barrier_violation_steps += int(np.count_nonzero(violated))
        self.bound_violation_steps += int(np.count_nonzero(error > trace.theta_ub[sl]))
        self.infeasible_steps += int(np.count_nonzero(infeasible))
        self.active_steps += int(np.count_nonzero(trace.active[sl]))
        if trace.fault.shape[0]:
            self.fault_steps += int(np.count_nonzero(trace.fault[sl]))
        self._add_to_series(first, hmax)
        self._lambda_bins.add(first, trace.lambda_min[sl])
        self.steps += stop - start

    def _note_rows(
        self, trace: Trace, first: int, sl: slice, violated: NDArray[np.bool_], infeasible: NDArray[np.bool_],
    ) -> None:
        """Which steps first had ``h > 0`` or an infeasible QP, and which barrier rows were involved."""
        d = trace.h.shape[1]
        if self.violation_rows is None:
            self.violation_rows = np.zeros(d, dtype=bool)
            self.infeasible_rows = np.zeros(d, dtype=bool)
            names = trace.names.get("barriers") if trace.names else None
            self.barrier_names = tuple(names) if names is not None and len(names) == d else None
        assert self.infeasible_rows is not None
        if violated.any():
            if self.first_violation_step is None:
                self.first_violation_step = first + int(np.argmax(violated))
            self.violation_rows |= np.any(trace.h[sl][violated] > 0.0, axis=0)
        if infeasible.any():
            if self.first_infeasible_step is None:
                self.first_infeasible_step = first + int(np.argmax(infeasible))
            if trace.slack.shape[0]:
                self.infeasible_rows |= np.any(trace.slack[sl][infeasible] > 0.0, axis=0)

    def row_names(self, which: NDArray[np.bool_] | None) -> list[str]:
        """The names (or ``row k``) of the barrier rows flagged in ``which``."""
        if which is None:
            return []
        names = self.barrier_names or tuple(f"row {k}" for k in range(which.size))
        return [name for name, hit in zip(names, which) if hit]

    def first_event(self, step: int | None, which: NDArray[np.bool_] | None) -> dict[str, Any] | None:
        """``{"time", "step", "barriers"}`` of a first event, or ``None`` if there was none."""
        if step is None:
            return None
        return {"time": step * self.dt, "step": int(step), "barriers": self.row_names(which)}

    def close(self) -> None:
        """Nothing to release (part of the sink protocol)."""

    def _add_to_series(self, first: int, hmax: NDArray[np.float64]) -> None:
        self._barrier_bins.add(first, hmax)

    def series(self) -> list[float]:
        """``max_i h_i`` over each 0.1 s bin so far (the last one partial if the rows end inside it)."""
        return self._barrier_bins.values()

    def lambda_series(self) -> list[float]:
        """``lambda_min(S)`` at the end of each 0.1 s bin so far (it never decreases, so this is the bin's max)."""
        return self._lambda_bins.values()

    @property
    def active_fraction(self) -> float | None:
        """Fraction of rows with the filter active (``None`` before any row)."""
        return self.active_steps / self.steps if self.steps else None

    @classmethod
    def of_trace(cls, trace: Trace, dt: float, theta_true: ArrayLike) -> "RunAggregates":
        """The aggregates of a whole trace, in one chunk."""
        out = cls(dt, theta_true)
        first_step = trace.first_step
        trace.first_step = 0  # a kept trace's rows are the run's steps
        try:
            out.write(trace, 0, trace.steps)
        finally:
            trace.first_step = first_step
        return out


@dataclass(frozen=True)
class EstimatorEnd:
    """The estimator's part of a run's summary (:meth:`RunSummary.from_aggregates`): its parameters' names, the estimate
    it started from (used when no row ran), where it ended (the estimate, its certificate ``theta_UB`` and
    ``lambda_min`` of its data), how many increments it refused and the restarts of its certificate."""

    theta_names: tuple[str, ...]
    theta_hat_initial: ArrayLike
    theta_hat_final: ArrayLike
    theta_ub_final: float
    lambda_min_final: float
    rejected_increments: int = 0
    certificate_resets: list[dict[str, Any]] | None = None


@dataclass(frozen=True)
class RunEnding:
    """How a run ended, for its summary: ``status`` (one of :data:`STATUSES`), why it stopped early and its first
    fault (``None`` when there was none)."""

    status: str = "completed"
    stop_reason: str | None = None
    first_fault: dict[str, Any] | None = None


@dataclass
class RunSummary:
    """One run, reduced to the numbers that say whether it was safe and how well it learned.

    A summary is written for every run that started, however it ended: ``status`` says
    how, and the counts cover the steps that ran. A value that is undefined (e.g. every
    ``*_initial`` when no step ran) is ``None`` (JSON ``null``) with the reason in
    ``null_reasons``; a summary never holds NaN or infinity.

    Attributes:
        scenario, mode: What ran.
        status: ``"completed"`` (all requested steps ran), ``"interrupted"`` (SIGINT,
            SIGTERM or a stop request; ``stop_reason`` names it) or ``"stopped"`` (an
            error stopped the run: ``stop_reason`` is its message).
        stop_reason: Why the run ended early, or ``None``.
        stopped_at: ``{"time": s, "step": k}``: the first step that did not complete
            (``k == steps``), or ``None`` for a completed run.
        physics_dt: Step [s]; duration: simulated time that ran [s] (``steps * dt``);
            requested_duration: what was asked [s]; steps: steps that ran (= rows recorded).
        theta_names, theta_true, theta_hat_initial, theta_hat_final: Parameters.
        theta_error_initial, theta_error_final: ``||theta_true - theta_hat||`` at the start and end.
        theta_bound_final: ``theta_UB`` at the end.
        lambda_min_final: ``lambda_min(S)`` at the end (0 until every direction is excited).
        lambda_min_series: ``{"dt": 0.1, "values": [...]}``, ``lambda_min(S)`` at the end of each
            bin (it never decreases): how the excitation grew over the run.
        max_barrier: Max over all steps and barriers of ``h_i(x)`` (position level, the
            paper's ``B``); ``<= 0`` means the run stayed in the safe set.
        max_barrier_series: ``{"dt": 0.1, "values": [...]}``, the max of ``h`` over each bin.
        barrier_violation_steps: Steps with any ``h_i > 0``.
        bound_violation_steps: Steps with ``||theta_tilde|| > theta_UB`` (the certificate failed).
        infeasible_steps: Steps where the QP had no solution (the relaxed QP was used).
        filter_active_fraction: Fraction of steps where the filter changed the nominal input.
        fault_steps: Steps with a fault (the filter reported one, or the estimator refused
            the step's data increment).
        first_fault: ``{"time": s, "step": k, "cause": str}`` of the first fault (including
            one that stopped the run), or ``None``.
        first_violation: ``{"time": s, "step": k, "barriers": [names]}``: the first step with some
            ``h_i > 0`` and every barrier row that had ``h_i > 0`` on some step; ``None`` if none did.
        first_infeasible: Likewise for the first infeasible step and every row that needed slack on
            some infeasible step; ``None`` if the QP was always feasible.
        rejected_increments: Data increments the estimator refused (non-finite).
        certificate_resets: Every self-check failure: ``{"time", "step", "residual", "threshold"}``
            (the certificate was found false on that step's data; the estimator restarted and
            the filter was robust from the next step).
        truth_changes: The scheduled changes of the true parameters that were applied:
            ``{"time", "step", "name", "value"}``.
        theta_true_final: The true parameters at the end (``theta_error_final`` is against them).
        wall_time_s, us_per_step: Wall time of the loop.
        recording: Path of the ``.rrd`` file, or ``None``.
        null_reasons: For each field that is ``None`` although it normally has a value, why.
    """

    scenario: str
    mode: str
    status: str
    stop_reason: str | None
    stopped_at: dict[str, Any] | None
    physics_dt: float
    duration: float
    requested_duration: float
    steps: int
    theta_names: list[str]
    theta_true: list[float]
    theta_hat_initial: list[float | None]
    theta_hat_final: list[float | None]
    theta_error_initial: float | None
    theta_error_final: float | None
    theta_bound_final: float | None
    lambda_min_final: float | None
    lambda_min_series: dict[str, Any]
    max_barrier: float | None
    max_barrier_series: dict[str, Any]
    barrier_violation_steps: int
    bound_violation_steps: int
    infeasible_steps: int
    filter_active_fraction: float | None
    fault_steps: int
    first_fault: dict[str, Any] | None
    rejected_increments: int
    certificate_resets: list[dict[str, Any]]
    truth_changes: list[dict[str, Any]]
    theta_true_final: list[float]
    wall_time_s: float
    us_per_step: float | None
    recording: str | None
    null_reasons: dict[str, str] = field(default_factory=dict)
    first_violation: dict[str, Any] | None = None
    first_infeasible: dict[str, Any] | None = None

    @classmethod
    def from_aggregates(
        cls,
        agg: RunAggregates,
        *,
        scenario: str,
        mode: str,
        estimator: EstimatorEnd,
        wall_time_s: float,
        recording: str | None,
        requested_duration: float | None = None,
        ending: RunEnding = RunEnding(),
        null_reasons: dict[str, str] | None = None,
        truth_changes: list[dict[str, Any]] | None = None,
        theta_true_final: ArrayLike | None = None,
    ) -> "RunSummary":
        """The summary of a run whose rows went through ``agg``.

        ``estimator.theta_hat_initial`` is used when no row ran (otherwise row 0's estimate is).
        """
        status, stop_reason, first_fault = ending.status, ending.stop_reason, ending.first_fault
        theta_names, theta_hat_initial, theta_hat_final = estimator.theta_names, estimator.theta_hat_initial, estimator.theta_hat_final
        theta_ub_final, lambda_min_final = estimator.theta_ub_final, estimator.lambda_min_final
        rejected_increments, certificate_resets = estimator.rejected_increments, estimator.certificate_resets
        if status not in STATUSES:
            raise ConfigurationError(f"status must be one of {list(STATUSES)}, got {status!r}")
        n, dt = agg.steps, agg.dt
        reasons = dict(null_reasons or {})
        theta_true = agg.theta_true
        truth_final = theta_true if theta_true_final is None else np.asarray(theta_true_final, dtype=float)
        theta_final = np.asarray(theta_hat_final, dtype=float)
        initial = agg.theta_hat_initial if agg.theta_hat_initial is not None else np.asarray(theta_hat_initial, dtype=float)
        if not n:
            for name in ("theta_error_initial", "max_barrier", "filter_active_fraction", "us_per_step"):
                reasons.setdefault(name, NO_STEPS)
        summary = cls(
            scenario=scenario,
            mode=mode,
            status=status,
            stop_reason=stop_reason,
            stopped_at=None if status == "completed" else {"time": n * dt, "step": n},
            physics_dt=dt,
            duration=n * dt,
            requested_duration=float(n * dt if requested_duration is None else requested_duration),
            steps=int(n),
            theta_names=list(theta_names),
            theta_true=theta_true.tolist(),
            theta_hat_initial=initial.tolist(),
            theta_hat_final=theta_final.tolist(),
            theta_error_initial=agg.theta_error_initial,
            theta_error_final=float(np.linalg.norm(truth_final - theta_final)),
            theta_bound_final=float(theta_ub_final),
            lambda_min_final=float(lambda_min_final),
            lambda_min_series={"dt": SERIES_DT, "values": agg.lambda_series()},
            max_barrier=agg.max_barrier if n else None,
            max_barrier_series={"dt": SERIES_DT, "values": agg.series()},
            barrier_violation_steps=agg.barrier_violation_steps,
            bound_violation_steps=agg.bound_violation_steps,
            infeasible_steps=agg.infeasible_steps,
            filter_active_fraction=agg.active_fraction,
            fault_steps=agg.fault_steps,
            first_fault=first_fault,
            rejected_increments=int(rejected_increments),
            certificate_resets=list(certificate_resets or []),
            truth_changes=list(truth_changes or []),
            theta_true_final=truth_final.tolist(),
            wall_time_s=float(wall_time_s),
            us_per_step=float(wall_time_s / n * 1e6) if n else None,
            recording=recording,
            null_reasons=reasons,
            first_violation=agg.first_event(agg.first_violation_step, agg.violation_rows),
            first_infeasible=agg.first_event(agg.first_infeasible_step, agg.infeasible_rows),
        )
        summary._clear_non_finite()
        return summary

    @classmethod
    def from_trace(
        cls,
        trace: Trace,
        *,
        scenario: str,
        mode: str,
        dt: float,
        theta_names: tuple[str, ...],
        theta_true: NDArray[np.float64],
        theta_hat_final: NDArray[np.float64],
        theta_ub_final: float,
        wall_time_s: float,
        recording: str | None,
        lambda_min_final: float | None = None,
    ) -> "RunSummary":
        """The summary of a completed run from its whole (kept) trace."""
        agg = RunAggregates.of_trace(trace, dt, theta_true)
        n = trace.steps
        lam = lambda_min_final if lambda_min_final is not None else (float(trace.lambda_min[n - 1]) if n else 0.0)
        estimator = EstimatorEnd(theta_names, theta_hat_final if not n else trace.theta_hat[0], theta_hat_final, theta_ub_final, lam)
        return cls.from_aggregates(agg, scenario=scenario, mode=mode, estimator=estimator, wall_time_s=wall_time_s, recording=recording)

    def _clear_non_finite(self) -> None:
        """Replace every NaN or infinite number by ``None``, noting why in ``null_reasons``."""
        for name, value in list(vars(self).items()):
            if isinstance(value, float) and not math.isfinite(value):
                setattr(self, name, None)
                self.null_reasons.setdefault(name, f"not finite ({value!r})")
            elif isinstance(value, list) and any(isinstance(x, float) and not math.isfinite(x) for x in value):
                setattr(self, name, [x if not isinstance(x, float) or math.isfinite(x) else None for x in value])
                self.null_reasons.setdefault(name, "some entries not finite")
        values = self.max_barrier_series["values"]
        if any(not math.isfinite(v) for v in values):
            self.max_barrier_series["values"] = [v if math.isfinite(v) else None for v in values]
            self.null_reasons.setdefault("max_barrier_series", "bins whose every h was non-finite are null")

    def to_dict(self) -> dict[str, Any]:
        """The fields as a dict for JSON; nested dicts are copies, the (long) lists are shared, not copied."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = dict(value) if isinstance(value, dict) else value
        return out

    def late_peak(self, fraction: float = 1.0 / 3.0) -> float | None:
        """``L``: max of ``max_barrier_series`` over the last ``fraction`` of the run (``None`` if empty)."""
        values = self.max_barrier_series["values"]
        start = int(len(values) * (1.0 - fraction))
        picked = [v for v in values[start:] if v is not None]
        return float(max(picked)) if picked else None

    def peak_between(self, t0: float, t1: float = float("inf")) -> float | None:
        """Max of ``max_barrier_series`` over the bins that start in ``[t0, t1)`` (``None`` if there are none)."""
        dt = self.max_barrier_series["dt"]
        values = self.max_barrier_series["values"]
        picked = [v for i, v in enumerate(values) if t0 <= i * dt + 1e-12 and i * dt < t1 - 1e-12 and v is not None]
        return float(max(picked)) if picked else None
