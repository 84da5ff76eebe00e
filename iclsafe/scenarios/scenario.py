"""A runnable scenario: one closed loop plus what is needed to report and draw it, and its result."""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..estimator import steps_in
from ..exceptions import ConfigurationError
from ..resources import MEMORY_FRACTION, available_memory, size_text
from ..filter import Mode
from ..simulation import ClosedLoop, EstimatorEnd, LoopOutcome, RunAggregates, RunEnding, RunSummary, StopRequest, Trace, check_output_path
from ..simulation.changes import TruthChange, schedule
from ..simulation.loop import DEFAULT_CHUNK_STEPS, checked_chunk_steps
from ..simulation.session import LoopSession
from ..recording.drawing import Drawing
from .check import CHECK_DURATION, CheckReport, check_scenario

if TYPE_CHECKING:
    from ..recording.recorder import RerunRecorder  # (rerun is imported only when a run records)

def _models_dir() -> Path:
    """Where the default MJCF models are: ``iclsafe/models`` in an installed wheel (copied there from the
    top-level ``models/`` at build, see ``setup.py``), else the source checkout's ``models/`` (editable install)."""
    package = Path(__file__).resolve().parents[1]
    packaged = package / "models"
    return packaged if packaged.is_dir() else package.parent / "models"


MODELS_DIR = _models_dir()


def model_label(model: object) -> str:
    """How a scenario reports its model: the path, or the compiled model's name."""
    import mujoco

    return "<compiled MjModel>" if isinstance(model, mujoco.MjModel) else str(model)


KEEP_TRACE_AUTO_BYTES = 128 * 2**20
"""``keep_trace=None`` keeps the whole trace when it needs at most this many bytes (128 MiB:
about 7 minutes of the point mass at 1 kHz, 5 of the two-link arm); longer runs are streamed."""

MAX_STEPS = 2**63 - 1
"""The most steps a run may have: its counts are 64-bit (the summary's, a campaign row's)."""



class RunResult:
    """A run that started: its summary and, if it was kept, its full trace.

    Attributes:
        summary: The run summary (``summary.status`` says how the run ended).
        stage_seconds: Wall time of the loop by stage [s] (see :class:`~iclsafe.simulation.Trace`).
    """

    def __init__(self, summary: RunSummary, trace: Trace | None, stage_seconds: dict[str, float] | None = None) -> None:
        self.summary = summary
        self._trace = trace
        self.stage_seconds = dict(stage_seconds or (trace.stage_seconds if trace is not None else {}))

    @property
    def has_trace(self) -> bool:
        """Whether every row of the run was kept in memory."""
        return self._trace is not None

    @property
    def trace(self) -> Trace:
        """Every row of the run (``trace.steps`` of them).

        Raises:
            ConfigurationError: The trace was not kept (``keep_trace=False``, or a run longer
                than ``KEEP_TRACE_AUTO_BYTES`` with the default ``keep_trace=None``).
        """
        if self._trace is None:
            raise ConfigurationError(
                "this run's trace was not kept (it was streamed to the summary and the recording); "
                "run with keep_trace=True to keep it, or read the recording with iclsafe.recording.read_columns"
            )
        return self._trace

    def __repr__(self) -> str:
        return f"RunResult(status={self.summary.status!r}, steps={self.summary.steps}, trace={'kept' if self.has_trace else 'not kept'})"


@dataclass(frozen=True)
class RunPlan:
    """What a run of a scenario opened before its first step (:meth:`Scenario.run`, :meth:`Scenario.session`)."""

    keep_trace: bool
    chunk_steps: int
    target: Path | None  # the recording's path
    aggregates: RunAggregates
    sinks: list[Any]  # the aggregates, then the recorder if any
    theta_hat_0: NDArray[np.float64]

    def abort(self) -> None:
        """The run did not start after all (the loop refused it): close the sinks that can be aborted without a row
        (the recorder removes its unfinished file; an existing recording stays untouched)."""
        for sink in self.sinks:
            abort = getattr(sink, "abort", None)
            if callable(abort):
                abort()


class ScenarioSession(LoopSession):
    """A :class:`~iclsafe.simulation.LoopSession` of a scenario (:meth:`Scenario.session`).

    Attributes:
        result: Once the session has ended (its duration used up, :meth:`close`, or a tick that raised), the
            :class:`RunResult` of the ticks that ran, with the run's summary; ``None`` before.
    """

    def __init__(self, scenario: Scenario, duration: float, plan: RunPlan, changes: Sequence[TruthChange]) -> None:
        self._scenario, self._duration, self._plan = scenario, duration, plan
        self.result: RunResult | None = None
        try:
            super().__init__(
                scenario.loop, duration, sinks=plan.sinks, keep_trace=plan.keep_trace, chunk_steps=plan.chunk_steps,
                changes=changes, reset=False,
            )
        except BaseException:
            plan.abort()
            raise

    def _ended(self) -> None:
        assert self.outcome is not None
        plan = self._plan
        self.result = self._scenario._result(self.outcome, plan.aggregates, self._duration, plan.theta_hat_0, plan.target)
        if self.outcome.error is not None:
            self.outcome.error.result = self.result  # type: ignore[attr-defined]


@dataclass
class Scenario:
    """Everything to run one scenario in one mode.

    Attributes:
        name: Scenario name (goes into the summary).
        mode: The filter's mode.
        loop: The closed loop, ready to run.
        theta_true: True parameters (evaluation only).
        drawing: 2-D drawing information for the recording.
        parameters: The gains and settings used, for reports.
    """

    name: str
    mode: Mode
    loop: ClosedLoop
    theta_true: NDArray[np.float64]
    drawing: Drawing
    parameters: dict[str, Any] = field(default_factory=dict)

    def run(
        self,
        duration: float,
        *,
        rrd: str | Path | None = None,
        keep_trace: bool | None = None,
        stop: StopRequest | None = None,
        chunk_steps: int = DEFAULT_CHUNK_STEPS,
        changes: Sequence[TruthChange] = (),
    ) -> RunResult:
        """Run for ``duration`` seconds from a fresh start, recording every step to ``rrd`` if given.

        Every call is a new run: the plant goes back to the initial state, the estimator
        and the filter are reset, time starts at 0 (see :class:`~iclsafe.simulation.ClosedLoop`);
        two calls give the same summary (apart from the wall time).

        Before anything is opened: the duration, the start (safe set, finite values, a
        controller that fits the model), the output path and the resources (the memory
        the run needs, the disk the recording needs) are checked; a run that fails there
        leaves an existing recording untouched.

        Args:
            duration: Simulated time [s]: a positive whole number of steps (Python or NumPy
                real; ``bool`` is refused).
            rrd: Record every step to this Rerun file.
            keep_trace: ``True``: keep every row in memory (``RunResult.trace``); ``False``:
                stream the rows to the summary and the recording only (memory independent of
                the duration); ``None`` (default): keep it when it needs at most
                ``KEEP_TRACE_AUTO_BYTES``.
            stop: Ends the run at the next step once it has a reason (status "interrupted");
                :func:`~iclsafe.simulation.handle_signals` sets it on SIGINT/SIGTERM.
            chunk_steps: Rows per chunk handed to the recording and the aggregates.
            changes: Changes of the true parameters during the run (e.g. ``TruthChange(20.0,
                "mass", 2.6)``), applied to the plant between steps; checked before anything is
                opened (names, times inside the run, the truth staying in ``Theta``).

        Returns:
            The result; ``result.summary.status`` is "completed", or "interrupted" after a stop request.

        Raises:
            ConfigurationError, UnsafeInitialStateError, ModelError: Before the run (nothing written).
            IclSafeError: An error that stopped the run part-way (e.g. ``ModelError`` for a
                constraint, ``FaultError`` for a non-finite state), after the recording is
                finalised; ``error.result`` holds the result so far (status "stopped").
            KeyboardInterrupt: Ctrl-C without :func:`~iclsafe.simulation.handle_signals`; the
                recording is finalised first and ``error.result`` holds the result (status "interrupted").
        """
        plan = self._plan(duration, rrd, keep_trace, chunk_steps, changes)
        try:
            outcome = self.loop.run(
                duration, sinks=plan.sinks, keep_trace=plan.keep_trace, chunk_steps=plan.chunk_steps, stop=stop,
                reset=False, changes=changes,
            )
        except BaseException:  # (refused before the first step: once it starts, run hands every error back in outcome)
            plan.abort()
            raise
        result = self._result(outcome, plan.aggregates, float(duration), plan.theta_hat_0, plan.target)
        if outcome.error is not None:
            outcome.error.result = result  # type: ignore[attr-defined]
            raise outcome.error
        return result

    def session(
        self,
        duration: float,
        *,
        rrd: str | Path | None = None,
        keep_trace: bool | None = None,
        chunk_steps: int = DEFAULT_CHUNK_STEPS,
        changes: Sequence[TruthChange] = (),
    ) -> ScenarioSession:
        """:meth:`run` one tick at a time, from a loop of your own (:class:`~iclsafe.simulation.LoopSession`: each
        ``tick()`` one physics step, the plant's ``MjData`` yours between ticks). The same checks before the start and
        the same sinks (the summary's aggregates, the recording to ``rrd``); once the session has ended,
        ``session.result`` is the :class:`RunResult` :meth:`run` would return for the ticks that ran.

        Raises:
            ConfigurationError, UnsafeInitialStateError, ModelError: As :meth:`run`, before anything is opened.
        """
        plan = self._plan(duration, rrd, keep_trace, chunk_steps, changes)
        return ScenarioSession(self, float(duration), plan, changes)

    def _plan(
        self, duration: float, rrd: str | Path | None, keep_trace: bool | None, chunk_steps: int, changes: Sequence[TruthChange],
    ) -> RunPlan:
        """What :meth:`run` and :meth:`session` check and open before the first step (the loop reset and checked)."""
        loop = self.loop
        dt = loop.dynamics.dt
        n = steps_in(duration, dt, "duration")
        chunk = checked_chunk_steps(chunk_steps)  # (before the recording is opened: a bad value leaves no file)
        loop.reset()
        loop.check_initial_state()
        keep = self._resolve_keep_trace(n, keep_trace, chunk)
        schedule(
            changes, theta_names=loop.dynamics.theta_names, theta_true=loop.plant.true_theta(),
            parameter_set=loop.estimator.parameter_set, dt=dt, steps=n,
        )
        target = None if rrd is None else check_output_path(rrd, "recording")
        self._check_resources(n, keep, chunk, target, 1, "duration", stream_hint=keep)
        aggregates = RunAggregates(dt, self.theta_true)
        sinks: list[Any] = [aggregates]
        if target is not None:
            sinks.append(self.recorder(target))
        return RunPlan(keep, chunk, target, aggregates, sinks, loop.estimator.theta_hat)

    def check_size(
        self, duration: float, *, keep_trace: bool = False, chunk_steps: int = DEFAULT_CHUNK_STEPS, rrd: str | Path | None = None,
        runs_at_once: int = 1, name: str = "duration",
    ) -> int:
        """The size rules of :meth:`run` alone, before anything is built for the run: ``duration`` is a positive whole
        number of steps that a 64-bit count holds, the memory of ``runs_at_once`` such runs is under ``MEMORY_FRACTION``
        of the memory available, and the recording (``rrd``) fits the free disk there. What ``iclsafe run``, ``check``,
        ``campaign`` and ``replay`` refuse up front. Returns the steps.

        Args:
            name: How the message names the duration (``"--duration"`` on the command line).

        Raises:
            ConfigurationError: One line naming the value, the estimate and what would fit.
        """
        n = steps_in(duration, self.loop.dynamics.dt, name)
        self.loop.require_sizes()
        self._check_resources(n, bool(keep_trace), chunk_steps, None if rrd is None else Path(rrd), runs_at_once, name)
        return n

    def check(self, duration: float = CHECK_DURATION, *, fixes: bool = True) -> CheckReport:
        """Whether the robust filter over ``Theta`` keeps the first ``duration`` seconds from the start
        (``icl`` is the robust filter until its first data), which rows fail and what would fix them
        (:func:`~iclsafe.scenarios.check.check_scenario`). The scenario is left as it was."""
        return check_scenario(self, duration, fixes=fixes)

    def _resolve_keep_trace(self, steps: int, keep_trace: bool | None, chunk_steps: int) -> bool:
        if keep_trace is None:
            return self.loop.memory_estimate(steps, keep_trace=True, chunk_steps=chunk_steps) <= KEEP_TRACE_AUTO_BYTES
        if not isinstance(keep_trace, (bool, np.bool_)):
            raise ConfigurationError(f"keep_trace must be True, False or None, got {keep_trace!r}")
        return bool(keep_trace)

    def recorder(self, path: str | Path) -> RerunRecorder:
        """A :class:`~iclsafe.recording.RerunRecorder` laid out for this scenario: its names, its
        drawing, the planar barrier set drawn in the world view, and the MuJoCo model if any."""
        from ..plants import MujocoPlant
        from ..recording import MujocoGeometry, RerunRecorder

        loop, drawing = self.loop, self.drawing
        planar_set, offset = None, 0
        for bset in loop.barrier_sets:
            k = bset.barriers[0].dim
            if k == 2 and offset == drawing.points_slice.start:
                planar_set = bset
            offset += k
        names = {
            "barriers": loop.barrier_names,
            "theta": tuple(loop.dynamics.theta_names),
            "inputs": tuple(loop.dynamics.input_names),
            "q": tuple(loop.dynamics.configuration_names()),
        }
        plant = loop.plant
        return RerunRecorder(
            path, names=names, theta_true=self.theta_true, title=f"{self.name} ({self.mode.value})", drawing=drawing,
            planar_set=planar_set, geometry=MujocoGeometry(plant.model) if isinstance(plant, MujocoPlant) else None,
        )

    def _check_resources(
        self, steps: int, keep_trace: bool, chunk_steps: int, rrd: Path | None, runs_at_once: int = 1, name: str = "duration",
        *, stream_hint: bool = False,
    ) -> None:
        """Refuse a run whose step count, memory (``runs_at_once`` of them) or recording cannot fit, naming the estimate."""
        loop = self.loop
        duration = steps * loop.dynamics.dt
        if steps > MAX_STEPS:
            raise ConfigurationError(
                f"{name} {duration:g} s is {float(steps):.3g} steps, more than the 2**63 - 1 a 64-bit count holds; choose a shorter {name}"
            )
        need = loop.memory_estimate(steps, keep_trace=keep_trace, chunk_steps=chunk_steps)
        have = available_memory()
        if have is not None and need * runs_at_once > MEMORY_FRACTION * have:
            hint = " (keep_trace=False streams the trace instead)" if stream_hint else ""
            at_once = f" per run, {size_text(need * runs_at_once)} for {runs_at_once} at once" if runs_at_once > 1 else ""
            raise ConfigurationError(
                f"{name} {duration:g} s ({steps} steps) needs about {size_text(need)} of memory{at_once}, more than "
                f"{MEMORY_FRACTION:.0%} of the {size_text(have)} available{hint}; choose a shorter {name}"
            )
        if rrd is not None:
            from ..recording import RerunRecorder

            per_step = self._recording_bytes_per_step()
            where = rrd.parent if str(rrd.parent) else Path(".")
            free = shutil.disk_usage(where).free
            need = RerunRecorder.FIXED_BYTES + steps * per_step
            if need > free:
                raise ConfigurationError(
                    f"the recording of {duration:g} s ({steps} steps) needs about {size_text(need)} "
                    f"(~{per_step} B per step and {size_text(RerunRecorder.FIXED_BYTES)} of header), more than the "
                    f"{size_text(free)} free in {str(where)!r}; record a shorter run or write elsewhere"
                )

    def _recording_bytes_per_step(self) -> int:
        from ..plants import MujocoPlant
        from ..recording import MujocoGeometry, RerunRecorder

        sizes = self.loop.require_sizes()
        plant = self.loop.plant
        moving = len(MujocoGeometry(plant.model).moving_bodies) if isinstance(plant, MujocoPlant) else 0
        return RerunRecorder.bytes_per_step(
            d=sizes["d"], m=sizes["m"], p=sizes["p"], nq=sizes["nq"], nv=sizes["nv"],
            n_reference=sizes["n_reference"], moving_bodies=moving,
        )

    def _result(
        self, outcome: LoopOutcome, aggregates: RunAggregates, duration: float, theta_hat_0: NDArray[np.float64],
        rrd: Path | None,
    ) -> RunResult:
        loop, est = self.loop, self.loop.estimator
        reasons: dict[str, str] = {}
        recording = None if rrd is None else str(rrd)
        if rrd is not None and outcome.steps == 0:
            recording = None
            reasons["recording"] = "no step ran; nothing was recorded and an existing file was left untouched"
        elif rrd is not None and "RerunRecorder" in outcome.sink_errors:
            recording = None
            reasons["recording"] = f"the recording failed: {outcome.sink_errors['RerunRecorder']}"
        summary = RunSummary.from_aggregates(
            aggregates,
            scenario=self.name,
            mode=self.mode.value,
            estimator=EstimatorEnd(
                theta_names=tuple(loop.dynamics.theta_names), theta_hat_initial=theta_hat_0, theta_hat_final=est.theta_hat,
                theta_ub_final=est.theta_ub, lambda_min_final=est.lambda_min, rejected_increments=est.rejected_increments,
                certificate_resets=outcome.certificate_resets,
            ),
            wall_time_s=outcome.wall_time_s,
            recording=recording,
            requested_duration=duration,
            ending=RunEnding(outcome.status, outcome.stop_reason, outcome.first_fault),
            null_reasons=reasons,
            truth_changes=outcome.truth_changes,
            theta_true_final=outcome.theta_true_final,
        )
        return RunResult(summary, outcome.trace, outcome.stage_seconds)
