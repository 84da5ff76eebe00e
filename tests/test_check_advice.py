"""``iclsafe check`` advice that works: every change it prints was tried, and applied it makes the check pass."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from iclsafe.control import EllipticSpiral, TimeScaled
from iclsafe.exceptions import ConfigurationError
from iclsafe.parameters import Box
from iclsafe.scenarios import CheckReport, Fix, PointMassConfig, Trial, point_mass

DURATION = 0.05  # the start fails from its first step (each infeasible step is costly): a short check keeps the test fast
START_V = (0.0, 0.75)  # [m/s] towards the upper walls, 0.4 m away
WIDE = ((0.5, 0.0, 0.0), (2.5, 1.6, 0.6))  # Theta about the truth (1.5, 0.8, 0.3), wider than the scenario's own


def moving_start(theta=None):  # type: ignore[no-untyped-def]
    """The point mass 0.4 m below its upper walls, moving up at 0.75 m/s: within the lifted safe set
    (psi <= 0), but the robust rows cannot brake it for every mass in Theta (and keep it out of the disk)."""
    config = replace(PointMassConfig(), initial_q=(0.0, 0.6))
    if theta is not None:
        config = replace(config, theta_lower=theta[0], theta_upper=theta[1])
    scenario = point_mass(mode="icl", config=config)
    scenario.loop.set_initial_state(scenario.loop.initial_state[0], np.array(START_V))
    return scenario


def advice_lines(text: str) -> list[str]:
    """The lines of advice in ``CheckReport.describe()``: the indented lines under its "(each tried):" header."""
    lines = text.splitlines()
    start = next(i for i, line in enumerate(lines) if line.endswith("(each tried):")) + 1
    out = []
    for line in lines[start:]:
        if not line.startswith("    "):
            break
        out.append(line)
    return out


@pytest.fixture(scope="module")
def report() -> CheckReport:
    return moving_start(WIDE).check(DURATION)


def test_the_printed_advice_applied_makes_the_check_pass(report: CheckReport) -> None:
    assert not report.feasible and report.infeasible_steps > 10
    assert report.fixes, report.describe()
    assert all(t.passes == (t.fix in report.fixes) for t in report.trials)
    text = report.describe()
    assert [line[4:] for line in advice_lines(text)] == [fix.description for fix in report.fixes]
    for fix in report.fixes:
        scenario = moving_start(WIDE)
        fix.apply(scenario)
        after = scenario.check(DURATION, fixes=False)
        assert after.feasible and after.infeasible_steps == 0 and after.steps == round(DURATION / 1e-3), fix.description
    kinds = {fix.kind: fix for fix in report.fixes}
    assert set(kinds) == {"theta", "class_k", "lift", "at_rest"}
    theta = kinds["theta"].value
    assert isinstance(theta, Box)
    np.testing.assert_allclose(theta.lower, [1.0, 0.4, 0.15])
    np.testing.assert_allclose(theta.upper, [2.0, 1.2, 0.45])
    assert kinds["theta"].description.startswith("Theta = [1, 2] x [0.4, 1.2] x [0.15, 0.45] (mass, damping_x, damping_y: 1/2")
    assert kinds["at_rest"].value is None and "now [0.0, 0.75]" in kinds["at_rest"].description
    assert kinds["class_k"].value == ((8.0, 2.0),) and "Linear(8) (now 2)" in kinds["class_k"].description
    assert kinds["lift"].value == ((2.0, 8.0),)
    # the smaller change passes, so neither Theta at 1/4 nor both gains raised is tried
    assert [t.fix.kind for t in report.trials].count("theta") == 1 and "class_k_and_lift" not in [t.fix.kind for t in report.trials]


def test_a_change_that_fails_is_reported_as_such_and_not_advised(report: CheckReport) -> None:
    failing = [t for t in report.trials if not t.passes]
    assert failing, report.describe()
    text = report.describe()
    advice = "\n".join(advice_lines(text))
    still = [line for line in text.splitlines() if line.startswith("  still infeasible with: ")]
    assert len(still) == 1
    for trial in failing:
        assert trial.fix.description not in advice and f"{trial.fix.description} ({trial.outcome})" in still[0]
        assert trial.outcome.startswith("infeasible from t=")
    # and it really fails: applied, the check is still infeasible
    scenario = moving_start(WIDE)
    failing[0].fix.apply(scenario)
    assert not scenario.check(0.01, fixes=False).feasible


def test_untested_advice_is_never_printed() -> None:
    """With the scenario's own Theta, [1, 3] x [0, 1.5]^2, half its width about its centre leaves out the true
    damping_y (0.3): not tried, so not advised; and the check leaves the scenario's start and reference as they were."""
    scenario = moving_start()
    report = scenario.check(0.01)
    assert not report.feasible and report.fixes
    assert not any(t.fix.kind == "theta" for t in report.trials)
    assert any("1/2 and 1/4 of its width" in note and "'damping_y': 0.3" in note for note in report.untried)
    text = report.describe()
    assert "Theta =" not in "\n".join(advice_lines(text)) and "narrow Theta, strengthen the actuators" not in text
    np.testing.assert_array_equal(scenario.loop.initial_state[1], START_V)
    assert type(scenario.loop.controller.reference) is EllipticSpiral  # type: ignore[attr-defined]
    assert scenario.loop.barrier_sets[0].gamma.gain == 2.0  # type: ignore[attr-defined]


def test_when_nothing_works_one_line_lists_what_was_tried() -> None:
    fix = Fix("class-K gains x4: set (a) Linear(8) (now 2)", "class_k", ((8.0, 2.0),))
    report = CheckReport("s", 1.0, 1000, 5, "completed", None, (), (Trial(fix, False, "infeasible from t=0.010 s"),))
    lines = report.describe().splitlines()
    assert lines[1:] == ["  none of the tried changes makes the start feasible: class-K gains x4: set (a) Linear(8) (now 2) "
                         "(infeasible from t=0.010 s)"]
    assert report.fixes == ()


def test_a_theta_fix_without_the_truth_is_refused() -> None:
    scenario = point_mass(mode="icl")
    with pytest.raises(ConfigurationError, match="leaves out the model's true parameters"):
        Fix("Theta = ...", "theta", Box([2.0, 0.0, 0.0], [3.0, 1.5, 1.5])).apply(scenario)


def test_a_theta_fix_rebuilds_the_estimator_and_the_filter() -> None:
    scenario = point_mass(mode="robust")
    box = Box([1.0, 0.5, 0.0], [2.0, 1.0, 0.5])
    Fix("Theta = ...", "theta", box).apply(scenario)
    loop = scenario.loop
    assert loop.estimator.parameter_set is box and loop.safety_filter.parameter_set is box
    assert loop.safety_filter.mode.value == "robust" and loop.safety_filter.relax_radius == 1.0
    np.testing.assert_array_equal(loop.estimator.theta_hat, box.center)
    assert loop.estimator.vartheta_bar == pytest.approx(box.diameter)


def test_time_scaled_reference_is_the_same_path_at_k_times_the_pace() -> None:
    base = EllipticSpiral(radii=(1.0, 0.5), omega=1.3, growth=0.4, max_scale=1.0, phase=0.2)
    slow = TimeScaled(base, 0.25)
    t = np.array([0.0, 0.7, 3.1, 9.0])
    p, v, a = slow.sample_many(t)
    p0, v0, a0 = base.sample_many(0.25 * t)
    np.testing.assert_allclose(p, p0)
    np.testing.assert_allclose(v, 0.25 * v0)
    np.testing.assert_allclose(a, 0.0625 * a0)
    one = slow(3.1)
    np.testing.assert_allclose(one.position, p[2])
    np.testing.assert_allclose(one.velocity, v[2])
    np.testing.assert_allclose(one.acceleration, a[2])
    h = 1e-6  # its velocity is the derivative of its position
    np.testing.assert_allclose((slow(0.7 + h).position - slow(0.7 - h).position) / (2 * h), v[1], rtol=1e-6, atol=1e-8)
    with pytest.raises(ConfigurationError):
        TimeScaled(base, 0.0)
