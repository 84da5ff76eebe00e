"""Before a run: can the robust filter keep this scenario's start, and which changes, tried, make it so?

``icl`` is the robust filter until its first data, so a start from which the robust rows are
infeasible is a start from which ``icl`` gives up as well. :func:`check_scenario` runs the
scenario's loop with a robust filter over ``Theta`` (whatever the scenario's own mode) for its
first ``duration`` seconds from the start state and reports every step on which the robust QP had
no solution, which rows needed slack and how much.

When there were any, it tries the changes a user can make to the scenario, each in a robust run of
the same ``duration`` (ended at its first infeasible step, since that one already fails):

- ``Theta`` narrowed about its centre to 1/2, then 1/4 of its width (only a narrowed box that still
  holds the model's true parameters: the guarantees need them inside);
- the barrier sets' class-K gains x4, their lifting gains (``BarrierSet.lift_gain``) x4 (a set with a speed limit
  keeps both: its lifting gain is the limit's scale, :mod:`iclsafe.barriers.joint_speeds`), and, only if
  neither alone works, both x4;
- the nominal controller's reference slowed to 1/2, then 1/4 of its pace (:class:`~iclsafe.control.TimeScaled`,
  the same path), when the controller tracks a reference;
- a start at rest, when the start moves.

Only the changes whose run passes are advice (:attr:`CheckReport.fixes`, each a :class:`Fix` with the
exact change and :meth:`Fix.apply` to make it); the others are reported as tried and failing, so
nothing is suggested that was not shown to work. Armature, actuator strength and the like are not
tried: they are the model, not the scenario's settings. Nothing of the scenario changes: its filter,
estimator, barrier sets, reference and start are put back, and its next run starts fresh.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np

from ..barriers import BarrierSet, Cubic, JointSpeedLimit, Linear
from ..control import ReferenceTracking, TimeScaled
from ..estimator import ICLEstimator
from ..exceptions import ConfigurationError, IclSafeError
from ..filter import FilterResult, Mode, SafetyFilter
from ..parameters import Box, ParameterSet
from ..simulation import StopRequest

CHECK_DURATION = 1.0
"""Seconds of the robust run :func:`check_scenario` makes by default."""

THETA_FRACTIONS = (0.5, 0.25)
"""Widths of the narrowed ``Theta`` tried, as fractions of its own (about its centre)."""

GAIN_FACTOR = 4.0
"""The factor the class-K and lifting gains are raised by."""

REFERENCE_SPEEDS = (0.5, 0.25)
"""Paces of the slowed reference tried (0.5: half as fast)."""

FixKind = Literal["theta", "class_k", "lift", "class_k_and_lift", "reference", "at_rest"]
"""What a :class:`Fix` changes."""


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
class Fix:
    """One change to a scenario that :func:`check_scenario` tries.

    Attributes:
        description: The change in words a user can apply (the numbers to set).
        kind: What it changes (:data:`FixKind`).
        value: The change itself: ``"theta"``: the new ``Theta`` (a :class:`~iclsafe.parameters.Box`);
            ``"class_k"``, ``"lift"``, ``"class_k_and_lift"``: ``(class-K gain, lifting gain)`` of every
            barrier set, in the loop's order (``None`` for a set with a speed limit, which keeps its gains); ``"reference"``: the reference's new pace (0.5: half as fast);
            ``"at_rest"``: ``None``.
    """

    description: str
    kind: FixKind
    value: Box | tuple[tuple[float, float] | None, ...] | float | None

    def apply(self, scenario: Any) -> None:
        """Make this change to ``scenario`` (a :class:`~iclsafe.scenarios.Scenario`) for its later runs.

        A ``"reference"`` fix wraps the controller's current reference, so applying it twice slows twice.

        Raises:
            ConfigurationError: The scenario cannot take it (another number of barrier sets, a ``Theta``
                without the model's true parameters, a controller without a reference).
        """
        _apply(scenario.loop, self)


@dataclass(frozen=True)
class Trial:
    """One change tried and how its robust run went.

    Attributes:
        fix: The change.
        passes: The robust run completed with a solution on every step.
        outcome: Why not, in words (empty when it passes).
    """

    fix: Fix
    passes: bool
    outcome: str = ""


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
        trials: Every change tried when the start failed, in the order tried.
        untried: Changes that were not tried, each with why (e.g. a narrowed ``Theta`` without the truth).
    """

    scenario: str
    duration: float
    steps: int
    infeasible_steps: int
    status: str
    stop_reason: str | None
    rows: tuple[RowShortfall, ...]
    trials: tuple[Trial, ...] = ()
    untried: tuple[str, ...] = ()

    @property
    def feasible(self) -> bool:
        """The robust filter met every row on every step and the run completed."""
        return self.infeasible_steps == 0 and self.status == "completed"

    @property
    def fixes(self) -> tuple[Fix, ...]:
        """The changes tried whose robust run passes: the only advice :meth:`describe` gives."""
        return tuple(t.fix for t in self.trials if t.passes)

    def describe(self) -> str:
        """A few lines for a person: the failing rows, then the changes shown to work, then those that did not."""
        head = f"{self.scenario}: robust rows over Theta for the first {self.duration:g} s from the start"
        if self.feasible:
            return f"{head}: feasible on every step ({self.steps} steps)"
        lines = [f"{head}: infeasible on {self.infeasible_steps} of {self.steps} steps"
                 + (f", then {self.status}: {self.stop_reason}" if self.status != "completed" else "")]
        for row in self.rows:
            lines.append(f"  row {row.name}: {row.steps} steps from t={row.first_time:.3f} s, worst slack {row.worst_slack:.3g}")
        failing = [f"{t.fix.description} ({t.outcome})" for t in self.trials if not t.passes]
        untried = f" (not tried: {'; '.join(self.untried)})" if self.untried else ""
        if self.fixes:
            lines.append(f"  feasible for the first {self.duration:g} s with any one of these changes (each tried):")
            lines.extend(f"    {fix.description}" for fix in self.fixes)
            if failing:
                lines.append("  still infeasible with: " + "; ".join(failing))
            if untried:
                lines.append(f"  {untried.strip()[1:-1]}")
        elif failing:
            lines.append("  none of the tried changes makes the start feasible: " + "; ".join(failing) + untried)
        elif self.trials == () and self.untried:
            lines.append(f"  no change was tried{untried}")
        return "\n".join(lines)


# ------------------------------------------------------------------ the changes

def _interval(lo: float, hi: float) -> str:
    return f"[{lo:.4g}, {hi:.4g}]"


def _fraction(x: float) -> str:
    return f"1/{round(1 / x)}" if abs(1 / x - round(1 / x)) < 1e-9 else f"{x:g}"


def _theta_fix(theta: Box, fraction: float, names: Sequence[str]) -> Fix:
    centre, half = 0.5 * (theta.lower + theta.upper), 0.5 * (theta.upper - theta.lower) * fraction
    box = Box(centre - half, centre + half)
    product = " x ".join(_interval(lo, hi) for lo, hi in zip(box.lower.tolist(), box.upper.tolist()))
    return Fix(f"Theta = {product} ({', '.join(names)}: {_fraction(fraction)} of its width about its centre)", "theta", box)


def _set_label(bset: BarrierSet) -> str:
    return f"set ({', '.join(bset.names)})"


def _speed_set(bset: BarrierSet) -> bool:
    """The set holds a joint speed limit: its lifting gain is the limit's scale (:mod:`iclsafe.barriers.joint_speeds`)."""
    return any(isinstance(b, JointSpeedLimit) for b in bset.barriers)


def _gain_fixes(sets: Sequence[BarrierSet], factor: float) -> list[Fix] | str:
    """Class-K x ``factor``, lifting x ``factor``, and both, for every set but a speed limit's (those keep theirs);
    or why none is tried: no set to tune, or a set's class-K function not a plain :class:`~iclsafe.barriers.Linear` or
    :class:`~iclsafe.barriers.Cubic` (its gain is not a number to scale)."""
    tuned = [not _speed_set(b) for b in sets]
    if not any(tuned):
        return "raised class-K or lifting gains: every barrier set is a speed limit, whose gains are the limit itself"
    if not all(type(b.gamma) in (Linear, Cubic) for b, t in zip(sets, tuned) if t):
        return "raised class-K gains: a barrier set's class-K function is not Linear or Cubic"
    olds = [(float(b.gamma.gain), float(b.lift_gain)) if t else (math.nan, float(b.lift_gain))  # type: ignore[attr-defined]
            for b, t in zip(sets, tuned)]
    f = f"{factor:g}"
    keep = None  # a speed limit's set: left as it is (_apply)
    k = tuple((g * factor, lam) if t else keep for (g, lam), t in zip(olds, tuned))
    lift = tuple((g, lam * factor) if t else keep for (g, lam), t in zip(olds, tuned))
    both = tuple((g * factor, lam * factor) if t else keep for (g, lam), t in zip(olds, tuned))
    shown = [(b, old) for b, old, t in zip(sets, olds, tuned) if t]
    return [
        Fix(f"class-K gains x{f}: " + ", ".join(f"{_set_label(b)} {type(b.gamma).__name__}({g * factor:g}) (now {g:g})"
                                            for b, (g, _) in shown), "class_k", k),
        Fix(f"lifting gains (lift_gain) x{f}: " + ", ".join(f"{_set_label(b)} {lam * factor:g} (now {lam:g})"
                                                         for b, (_, lam) in shown), "lift", lift),
        Fix(f"class-K and lifting gains x{f}: " + ", ".join(
            f"{_set_label(b)} {type(b.gamma).__name__}({g * factor:g}), lift_gain {lam * factor:g} (now {g:g}, {lam:g})"
            for b, (g, lam) in shown), "class_k_and_lift", both),
    ]


def _reference_fix(speed: float) -> Fix:
    return Fix(
        f"the nominal controller's reference {_fraction(speed)} as fast (the same path in {1 / speed:g}x the time: "
        f"reference = TimeScaled(reference, {speed:g}))", "reference", float(speed),
    )


def _at_rest_fix(v0: np.ndarray) -> Fix:
    return Fix(f"start at rest: initial velocity 0 (now {np.round(v0, 6).tolist()})", "at_rest", None)


def _apply(loop: Any, fix: Fix) -> None:
    kind, value = fix.kind, fix.value
    if kind == "theta":
        assert isinstance(value, Box)
        _set_theta(loop, value)
    elif kind in ("class_k", "lift", "class_k_and_lift"):
        gains = value
        assert isinstance(gains, tuple)
        if len(gains) != len(loop.barrier_sets):
            raise ConfigurationError(f"this fix sets the gains of {len(gains)} barrier sets; the scenario has {len(loop.barrier_sets)}")
        sets = []
        for bset, gains_of_set in zip(loop.barrier_sets, gains):
            if gains_of_set is None:  # a speed limit's set keeps its gains
                sets.append(bset)
                continue
            gain, lift = gains_of_set
            if type(bset.gamma) not in (Linear, Cubic):
                raise ConfigurationError(f"the class-K function of {_set_label(bset)} is {bset.gamma!r}, not Linear or Cubic")
            sets.append(replace(bset, gamma=type(bset.gamma)(gain), lift_gain=lift))
        loop.barrier_sets = tuple(sets)
        loop.row_builder = loop.dynamics.bind(loop.barrier_sets)
        loop.barrier_names = loop.row_builder.names
    elif kind == "reference":
        controller = loop.controller
        if not isinstance(controller, ReferenceTracking):
            raise ConfigurationError(f"the nominal controller {type(controller).__name__} tracks no reference to slow down")
        assert isinstance(value, float)
        controller.reference = TimeScaled(controller.reference, value)
    elif kind == "at_rest":
        q0, v0 = loop.initial_state
        loop.set_initial_state(q0, np.zeros_like(v0))
    else:
        raise ConfigurationError(f"unknown fix kind {kind!r}")


def _set_theta(loop: Any, box: Box) -> None:
    """A new estimator and filter over ``box``, with every other setting of the scenario's own."""
    truth = loop.plant.true_theta()
    if not box.contains(truth):
        raise ConfigurationError(f"Theta={box.describe()} leaves out the model's true parameters {truth.tolist()}")
    est, own = loop.estimator, loop.safety_filter
    # the scenario's default estimate is the centre of its Theta: the new box's centre then; a chosen one, projected
    at_centre = np.array_equal(est.theta_hat_0, est.parameter_set.center)
    theta_hat_0 = box.center if at_centre else box.project(est.theta_hat_0)
    # vartheta_bar bounds ||theta_hat_0 - theta||: the new box's diameter always does, a smaller one of the user's
    # only while theta_hat_0 stays where it was
    moved = not np.array_equal(theta_hat_0, est.theta_hat_0)
    vartheta = box.diameter if moved else min(est.vartheta_bar, box.diameter)
    estimator = ICLEstimator(
        n_equations=est.n_equations, dt=est.dt, window=est.window_steps * est.dt, sample_period=est.sample_steps * est.dt,
        gain=None if est.rate is not None else est.gain, rate=est.rate, theta_hat_0=theta_hat_0, parameter_set=box,
        vartheta_bar=vartheta, data_tolerance=est.data_tolerance, theta_names=est.theta_names, self_check=est.self_check,
    )
    loop.estimator = estimator
    loop.safety_filter = SafetyFilter(
        box, own.u_lower, own.u_upper, mode=own.mode, theta_true=own.theta_true, solver=own.spawn_backend(), icl_bound=own.icl_bound,
        guard_changes=own.guard_changes, input_weight=own.input_weight, tuning=own.tuning,
    )


# ------------------------------------------------------------------ the runs

class _Probe(SafetyFilter):
    """A robust filter that counts its infeasible steps and, for a trial, asks the run to end at the first."""

    def __init__(self, *args: Any, stop: StopRequest | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.stop = stop
        self.first_infeasible: float | None = None
        self.infeasible_steps = 0

    def __call__(self, *args: Any, **kwargs: Any) -> FilterResult:
        result = super().__call__(*args, **kwargs)
        if result.infeasible:
            self.infeasible_steps += 1
            if self.stop is not None:
                self.stop.request("infeasible")
        return result


def _robust_run(scenario: Any, theta: ParameterSet, duration: float, *, trial: bool):  # type: ignore[no-untyped-def]
    """The scenario's loop for ``duration`` s with a robust filter over ``theta``; its own filter is put back.

    ``trial``: end at the first infeasible step and keep no trace (whether it passes is all a trial needs)."""
    loop = scenario.loop
    own = loop.safety_filter
    stop = StopRequest() if trial else None
    robust = _Probe(theta, own.u_lower, own.u_upper, mode=Mode.ROBUST, solver=own.spawn_backend(), stop=stop, input_weight=own.input_weight)
    try:
        loop.safety_filter = robust
        outcome = loop.run(duration, keep_trace=not trial, stop=stop)
    finally:
        loop.safety_filter = own
        loop.reset()
    return outcome, robust


def keeps_start(scenario: Any, duration: float = CHECK_DURATION) -> bool:
    """Whether the robust filter over ``Theta`` keeps the first ``duration`` s of ``scenario`` (every step feasible, the
    run completed): :func:`check_scenario`'s verdict without its report, ended at the first infeasible step (what a
    campaign's start check needs; the scenario is left as it was)."""
    outcome, probe = _robust_run(scenario, scenario.loop.estimator.parameter_set, duration, trial=True)
    return bool(outcome.status == "completed" and probe.infeasible_steps == 0)


def _try(scenario: Any, fix: Fix, duration: float) -> Trial:
    """Make ``fix``, run robustly, undo it."""
    loop = scenario.loop
    controller = loop.controller
    saved = (loop.estimator, loop.safety_filter, loop.barrier_sets, loop.row_builder, loop.barrier_names, loop.initial_state)
    reference = getattr(controller, "reference", None)
    try:
        _apply(loop, fix)
        outcome, probe = _robust_run(scenario, loop.estimator.parameter_set, duration, trial=True)
    except IclSafeError as err:  # the change makes the start itself invalid: it is no fix
        return Trial(fix, False, f"the start is refused: {' '.join(str(err).split())}")
    finally:
        loop.estimator, loop.safety_filter, loop.barrier_sets, loop.row_builder, loop.barrier_names, initial = saved
        if reference is not None:
            controller.reference = reference
        loop.set_initial_state(*initial)
        loop.reset()
    if outcome.status == "completed" and probe.infeasible_steps == 0:
        return Trial(fix, True)
    if probe.infeasible_steps:
        return Trial(fix, False, f"infeasible from t={(outcome.steps - 1) * loop.dynamics.dt:.3f} s")
    return Trial(fix, False, f"{outcome.status}: {outcome.stop_reason}")


def _candidates(scenario: Any) -> tuple[list[list[Fix]], list[str]]:
    """The changes to try, in families (a family stops at its first passing change), and those left untried."""
    loop = scenario.loop
    theta = loop.estimator.parameter_set
    truth = loop.plant.true_theta()
    families: list[list[Fix]] = []
    untried: list[str] = []
    if isinstance(theta, Box):
        narrowed: list[tuple[float, Fix]] = []
        left_out: list[tuple[float, Fix]] = []
        for fraction in THETA_FRACTIONS:
            fix = _theta_fix(theta, fraction, loop.dynamics.theta_names)
            assert isinstance(fix.value, Box)
            (narrowed if fix.value.contains(truth) else left_out).append((fraction, fix))
        families.append([fix for _, fix in narrowed])
        if left_out:
            widths = " and ".join(_fraction(f) for f, _ in left_out)
            untried.append(
                f"Theta at {widths} of its width about its centre, which leaves out the model's true parameters "
                f"{dict(zip(loop.dynamics.theta_names, np.round(truth, 6).tolist()))}"
            )
    else:
        untried.append(f"a narrower Theta: {type(theta).__name__} is not a box")
    gains = _gain_fixes(loop.barrier_sets, GAIN_FACTOR)
    if isinstance(gains, str):
        untried.append(gains)
    else:
        families.extend([[gains[0]], [gains[1]], [gains[2]]])
    if isinstance(loop.controller, ReferenceTracking):
        families.append([_reference_fix(s) for s in REFERENCE_SPEEDS])
    else:
        untried.append(f"a slower reference: the nominal controller {type(loop.controller).__name__} tracks none")
    v0 = loop.initial_state[1]
    if np.any(v0 != 0.0):
        families.append([_at_rest_fix(v0)])
    return families, untried


def check_scenario(scenario, duration: float = CHECK_DURATION, *, fixes: bool = True) -> CheckReport:  # type: ignore[no-untyped-def]
    """Run the robust filter over ``Theta`` for the first ``duration`` s of ``scenario`` (module docstring).

    Args:
        scenario: A :class:`~iclsafe.scenarios.Scenario` (any mode; left as it was).
        duration: Simulated seconds.
        fixes: When infeasible, also try the changes of the module docstring (:attr:`CheckReport.trials`).

    Raises:
        ConfigurationError, UnsafeInitialStateError, ModelError: The start itself is invalid (as for a run), or the
            check's run cannot fit (the size rules of a run, :meth:`~iclsafe.scenarios.Scenario.check_size`).
    """
    loop = scenario.loop
    theta = loop.estimator.parameter_set
    scenario.check_size(duration, keep_trace=True)  # the rule of a run, before the trace is allocated
    outcome, _ = _robust_run(scenario, theta, duration, trial=False)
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
    families, untried = _candidates(scenario)
    trials: list[Trial] = []
    gains_pass = False
    for family in families:
        if family and family[0].kind == "class_k_and_lift" and gains_pass:
            continue  # both raised only when neither alone works: the smaller change is the advice
        for fix in family:
            trial = _try(scenario, fix, duration)
            trials.append(trial)
            if trial.passes:
                gains_pass = gains_pass or fix.kind in ("class_k", "lift")
                break
    return replace(report, trials=tuple(trials), untried=tuple(untried))
