"""Before a run: can the robust filter keep this scenario's start, and what would fix it if not?

``icl`` is the robust filter until its first data, so a start from which the robust rows are
infeasible is a start from which ``icl`` gives up as well. :func:`check_scenario` runs the
scenario's loop with a robust filter over ``Theta`` (whatever the scenario's own mode) for its
first ``duration`` seconds from the start state and reports every step on which the robust QP had
no solution, which rows needed slack and how much, and, if there were any, which changes make
it feasible: ``Theta`` narrowed about its centre (to 1/2 or 1/4 of its width), or the class-K gains
of every barrier set raised (x4: more room to move towards a barrier at rest). Nothing of the
scenario changes: its filter and barrier sets are put back, and its next run starts fresh.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..barriers import BarrierSet, Cubic, Linear
from ..exceptions import ConfigurationError
from ..filter import Mode, SafetyFilter
from ..parameters import Box, ParameterSet

CHECK_DURATION = 1.0
"""Seconds of the robust run :func:`check_scenario` makes by default."""


@dataclass(frozen=True)
class RowShortfall:
    """One barrier row the robust filter could not meet.

    Attributes:
        name: The barrier.
        steps: Steps on which it needed slack.
        first_time: The first of them [s].
        worst_slack: The largest slack it needed, in the row's units.
    """

    name: str
    steps: int
    first_time: float
    worst_slack: float


@dataclass(frozen=True)
class CheckReport:
    """What :func:`check_scenario` found.

    Attributes:
        scenario: The scenario's name.
        duration: Seconds of the robust run.
        steps: Steps it ran.
        infeasible_steps: Steps whose robust QP had no solution.
        status: The robust run's status ("completed", or "stopped" with ``stop_reason``).
        stop_reason: Why it stopped early, or ``None``.
        rows: Every row that needed slack, worst first.
        fixes: For each change tried when the start failed: ``(description, passes)``.
    """

    scenario: str
    duration: float
    steps: int
    infeasible_steps: int
    status: str
    stop_reason: str | None
    rows: tuple[RowShortfall, ...]
    fixes: tuple[tuple[str, bool], ...] = ()

    @property
    def feasible(self) -> bool:
        """The robust filter met every row on every step and the run completed."""
        return self.infeasible_steps == 0 and self.status == "completed"

    def describe(self) -> str:
        """A few lines for a person."""
        head = f"{self.scenario}: robust rows over Theta for the first {self.duration:g} s from the start"
        if self.feasible:
            return f"{head}: feasible on every step ({self.steps} steps)"
        lines = [f"{head}: infeasible on {self.infeasible_steps} of {self.steps} steps"
                 + (f", then {self.status}: {self.stop_reason}" if self.status != "completed" else "")]
        for row in self.rows:
            lines.append(f"  row {row.name}: {row.steps} steps from t={row.first_time:.3f} s, worst slack {row.worst_slack:.3g}")
        working = [text for text, passes in self.fixes if passes]
        tried = [text for text, passes in self.fixes if not passes]
        if working:
            lines.append("  feasible with: " + "; ".join(working))
        if tried:
            lines.append("  still infeasible with: " + "; ".join(tried))
        if not working:
            lines.append("  the actuators cannot meet these rows for every parameter in Theta: narrow Theta, "
                         "strengthen the actuators, or start farther from the barriers")
        return "\n".join(lines)


def _narrowed(theta: ParameterSet, fraction: float) -> ParameterSet:
    if not isinstance(theta, Box):
        raise ConfigurationError("only a Box Theta can be narrowed")
    centre, half = 0.5 * (theta.lower + theta.upper), 0.5 * (theta.upper - theta.lower) * fraction
    return Box(centre - half, centre + half)


def _faster(sets: Sequence[BarrierSet], factor: float) -> list[BarrierSet] | None:
    out = []
    for bset in sets:
        gamma = bset.gamma
        if isinstance(gamma, Linear) and type(gamma) is Linear:
            out.append(replace(bset, gamma=Linear(gamma.gain * factor)))
        elif isinstance(gamma, Cubic) and type(gamma) is Cubic:
            out.append(replace(bset, gamma=Cubic(gamma.gain * factor)))
        else:
            return None
    return out


def _robust_run(scenario, theta: ParameterSet, sets: Sequence[BarrierSet] | None, duration: float):  # type: ignore[no-untyped-def]
    """The scenario's loop for ``duration`` s with a robust filter over ``theta`` (and other barrier sets); restores the loop."""
    loop = scenario.loop
    own = loop.safety_filter
    robust = SafetyFilter(theta, own.u_lower, own.u_upper, mode=Mode.ROBUST, solver=own.spawn_backend())
    saved = (loop.safety_filter, loop.barrier_sets, loop.row_builder, loop.barrier_names)
    try:
        loop.safety_filter = robust
        if sets is not None:
            loop.barrier_sets = tuple(sets)
            loop.row_builder = loop.dynamics.bind(loop.barrier_sets)
        outcome = loop.run(duration, keep_trace=True)
    finally:
        loop.safety_filter, loop.barrier_sets, loop.row_builder, loop.barrier_names = saved
        loop.reset()
    return outcome


def check_scenario(scenario, duration: float = CHECK_DURATION, *, fixes: bool = True) -> CheckReport:  # type: ignore[no-untyped-def]
    """Run the robust filter over ``Theta`` for the first ``duration`` s of ``scenario`` (module docstring).

    Args:
        scenario: A :class:`~iclsafe.scenarios.Scenario` (any mode; left as it was).
        duration: Simulated seconds.
        fixes: When infeasible, also try a narrower ``Theta`` and faster class-K gains.

    Raises:
        ConfigurationError, UnsafeInitialStateError, ModelError: The start itself is invalid (as for a run), or the
            check's run cannot fit (the size rules of a run, :meth:`~iclsafe.scenarios.Scenario.check_size`).
    """
    loop = scenario.loop
    theta = loop.estimator.parameter_set
    scenario.check_size(duration, keep_trace=True)  # the rule of a run, before the trace is allocated
    outcome = _robust_run(scenario, theta, None, duration)
    trace = outcome.trace
    n = trace.steps
    infeasible = trace.infeasible[:n]
    rows = []
    for i, name in enumerate(loop.barrier_names):
        needed = infeasible & (trace.slack[:n, i] > 0.0)
        if needed.any():
            first = int(np.flatnonzero(needed)[0])
            rows.append(RowShortfall(name, int(needed.sum()), float(trace.time[first]), float(trace.slack[:n, i][needed].max())))
    rows.sort(key=lambda r: -r.worst_slack)
    report = CheckReport(
        scenario.name, float(duration), n, int(infeasible.sum()), outcome.status, outcome.stop_reason, tuple(rows),
    )
    if report.feasible or not fixes:
        return report
    tried: list[tuple[str, bool]] = []
    if isinstance(theta, Box):
        for fraction in (0.5, 0.25):
            narrow = _robust_run(scenario, _narrowed(theta, fraction), None, duration)
            passes = narrow.status == "completed" and not narrow.trace.infeasible[: narrow.trace.steps].any()
            box = _narrowed(theta, fraction)
            tried.append((f"Theta narrowed to {fraction:g} of its width about its centre ({box.describe()})", passes))
            if passes:
                break
    faster = _faster(loop.barrier_sets, 4.0)
    if faster is not None:
        run = _robust_run(scenario, theta, faster, duration)
        passes = run.status == "completed" and not run.trace.infeasible[: run.trace.steps].any()
        tried.append(("every barrier set's class-K gain x4", passes))
    return replace(report, fixes=tuple(tried))
