"""Non-finite values reaching the filter are faults: counted, never applied as a silent "solved" step."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from iclsafe import ConfigurationError
from iclsafe.dynamics import ConstraintRows
from iclsafe.filter import SafetyFilter
from iclsafe.parameters import Box
from iclsafe.scenarios import paper_example, point_mass

BOX = Box([1.0, 0.0, 0.0], [3.0, 1.5, 1.5])


class _Clock:
    """Counts physics steps (one estimator update per step)."""

    def __init__(self) -> None:
        self.step = 0


class _Estimator:
    """The real estimator, with a NaN/inf estimate or certificate on chosen steps."""

    def __init__(self, inner, clock: _Clock, bad_steps: dict[int, str]) -> None:  # type: ignore[no-untyped-def]
        self._inner, self._clock, self._bad = inner, clock, bad_steps

    @property
    def theta_hat(self):  # type: ignore[no-untyped-def]
        value = self._inner.theta_hat
        if self._bad.get(self._clock.step) == "theta_hat":
            value[0] = math.nan
        return value

    @property
    def theta_ub(self) -> float:
        kind = self._bad.get(self._clock.step)
        return math.inf if kind == "theta_ub" else -1.0 if kind == "negative" else self._inner.theta_ub

    def update(self, Y, z):  # type: ignore[no-untyped-def]
        self._clock.step += 1
        return self._inner.update(Y, z)

    def reset(self) -> None:
        self._clock.step = 0
        self._inner.reset()

    def __getattr__(self, name):  # type: ignore[no-untyped-def]
        return getattr(self._inner, name)


def _inject(scenario, rng: np.random.Generator, steps: int, kinds: list[str]) -> set[int]:  # type: ignore[no-untyped-def]
    """Wire NaN/inf injections into data, estimate and rows on random steps; returns the steps hit."""
    loop = scenario.loop
    clock = _Clock()
    hit: dict[int, str] = {}
    for step in rng.choice(np.arange(5, steps - 1), size=12, replace=False).tolist():
        hit[int(step)] = str(rng.choice(kinds))
    estimate_kinds = {k: v for k, v in hit.items() if v in ("theta_hat", "theta_ub", "negative")}
    loop.estimator = _Estimator(loop.estimator, clock, estimate_kinds)
    dyn, builder = loop.dynamics, loop.row_builder
    real_increment, real_prepare = dyn.icl_increment, builder.prepare

    def increment(u, q, v):  # type: ignore[no-untyped-def]
        Y, z = real_increment(u, q, v)
        if hit.get(clock.step) == "data":
            Y = Y.copy()
            Y[0, 0] = rng.choice([math.nan, math.inf])
        return Y, z

    class Injected:
        """The step's rows, with a NaN or -inf put into one row's c at every input on a hit step."""

        def __init__(self, step):  # type: ignore[no-untyped-def]
            self.step = step
            self.h, self.psi, self.target = step.h, step.psi, step.target
            self.index = int(rng.integers(step.h.size))
            self.value = rng.choice([math.nan, -math.inf])

        def at(self, u):  # type: ignore[no-untyped-def]
            r = self.step.at(u)
            if hit.get(clock.step) == "rows":
                c = r.c.copy()
                c[self.index] = self.value
                r = r._replace(c=c)
            return r

    def prepare(context):  # type: ignore[no-untyped-def]
        return Injected(real_prepare(context))

    real_arguments = builder.step_arguments

    def step_arguments():  # type: ignore[no-untyped-def]
        # the one-call step (RowBuilder.step_arguments) does not go through prepare: a step whose rows are hit takes prepare's path
        return None if hit.get(clock.step) == "rows" else real_arguments()

    dyn.icl_increment = increment  # type: ignore[method-assign]
    builder.prepare = prepare  # type: ignore[method-assign]
    builder.step_arguments = step_arguments  # type: ignore[method-assign]
    return set(hit)


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow], phases=[Phase.explicit, Phase.generate])
@given(seed=st.integers(0, 2**31 - 1))
def test_injected_faults_are_all_counted_and_no_unsafe_step_is_reported_solved(seed: int) -> None:
    """NaN/inf into the data, the estimate, the certificate and the rows over a 10 s run of the paper example."""
    rng = np.random.default_rng(seed)
    scenario = paper_example("icl")
    hit = _inject(scenario, rng, 10000, ["data", "theta_hat", "theta_ub", "negative", "rows"])
    result = scenario.run(10.0, keep_trace=True)
    trace, summary = result.trace, result.summary
    assert summary.status == "completed" and summary.steps == 10000
    assert summary.fault_steps == len(hit)
    assert sorted(np.flatnonzero(trace.fault[: trace.steps]).tolist()) == sorted(hit)
    reported_solved = ~trace.fault[: trace.steps] & ~trace.infeasible[: trace.steps]
    assert np.all(trace.h[: trace.steps][reported_solved].max(axis=1) <= 0.0)
    assert np.all(np.isfinite(summary.theta_hat_final))  # the estimator itself never took the NaNs in
    # the certificate stayed true through every fault (on the fault steps the trace holds the injected value)
    error = np.linalg.norm(trace.theta_hat[: trace.steps] - scenario.theta_true, axis=1)
    clean = ~trace.fault[: trace.steps]
    assert np.all(error[clean] <= trace.theta_ub[: trace.steps][clean])


def test_injected_faults_on_the_point_mass_keep_it_safe() -> None:
    rng = np.random.default_rng(5)
    scenario = point_mass(mode="icl")
    hit = _inject(scenario, rng, 5000, ["data", "theta_hat", "theta_ub", "negative", "rows"])
    result = scenario.run(5.0, keep_trace=True)
    trace, summary = result.trace, result.summary
    assert summary.fault_steps == len(hit) and summary.barrier_violation_steps == 0
    assert summary.first_fault is not None and summary.first_fault["step"] == min(hit)
    assert np.flatnonzero(trace.fault[: trace.steps]).tolist() == sorted(hit)  # recorded on exactly those steps


def _rows(a, c) -> ConstraintRows:  # type: ignore[no-untyped-def]
    a = np.atleast_2d(np.asarray(a, dtype=float))
    d = a.shape[0]
    return ConstraintRows(a=a, phi=np.zeros((d, 3)), c=np.asarray(c, dtype=float), h=np.zeros(d), psi=np.zeros(d),
                          y=np.zeros(2), target=np.zeros(d), remainder=np.zeros(d))


def test_a_nan_certificate_uses_the_robust_bound_and_says_so() -> None:
    """Before, a NaN certificate made every bound NaN, PIQP dropped the rows and u_nom was applied as 'solved'."""
    filt = SafetyFilter(BOX, [-10.0, -10.0], [10.0, 10.0], mode="icl")
    r = _rows([[1.0, 0.0]], [0.0])._replace(phi=np.array([[1.0, 1.0, 1.0]]))
    result = filt(r, np.array([5.0, 0.0]), BOX.center, math.nan)
    assert result.fault is not None and "robust bound used" in result.fault
    np.testing.assert_allclose(result.theta_con, BOX.support(r.phi))
    assert result.u[0] <= -float(BOX.support(r.phi)[0]) + 1e-7  # the row held with the robust bound
    negative = filt(r, np.array([5.0, 0.0]), BOX.center, -1.0)
    assert negative.fault is not None and "invalid certificate theta_UB=-1.0" in negative.fault


def test_non_finite_rows_are_a_fault_with_a_fallback_input_not_the_nominal() -> None:
    filt = SafetyFilter(BOX, [-10.0, -10.0], [10.0, 10.0], mode="robust")
    result = filt(_rows([[1.0, 0.0], [0.0, 1.0]], [math.nan, 3.0]), np.array([5.0, 5.0]), BOX.center, 1.0)
    assert result.fault == "non-finite rows [0]: least-violation input of the finite ones"
    assert result.infeasible and result.status == "fallback"
    assert result.u[1] <= -3.0 + 1e-6  # the finite row holds


def test_a_nominal_input_of_the_wrong_shape_or_not_finite() -> None:
    filt = SafetyFilter(BOX, [-10.0, -10.0], [10.0, 10.0], mode="robust")
    with pytest.raises(ConfigurationError, match=r"u_nom must have shape \(2,\), got \(\)"):
        filt(_rows([[1.0, 0.0]], [0.0]), np.float64(1.0), BOX.center, 1.0)
    result = filt(_rows([[1.0, 0.0]], [0.0]), np.array([math.nan, 1.0]), BOX.center, 1.0)
    assert result.fault is not None and "non-finite nominal input" in result.fault
    assert np.all(np.isfinite(result.u))


def test_nan_actuator_limits_are_refused() -> None:
    with pytest.raises(ConfigurationError, match="no NaN"):
        SafetyFilter(BOX, [math.nan, -1.0], [1.0, 1.0])


def test_rows_of_the_wrong_shape_get_one_line_error() -> None:
    filt = SafetyFilter(BOX, [-10.0, -10.0], [10.0, 10.0], mode="robust")
    bad = _rows([[1.0, 0.0, 0.0]], [0.0])
    with pytest.raises(ConfigurationError, match=r"rows must have a of shape \(d, 2\), phi of shape \(d, 3\) and c of shape \(d,\), got \(1, 3\)"):
        filt(bad, np.zeros(2), BOX.center, 1.0)
