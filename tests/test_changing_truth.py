"""The truth changes mid-run: the self-check finds the false certificate, the filter falls back, the estimator relearns."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from conftest import run_demo
from iclsafe import ConfigurationError
from iclsafe.recording import read_columns
from iclsafe.scenarios import PointMassConfig, point_mass
from iclsafe.simulation import TruthChange

PICKUP = [TruthChange(20.0, "mass", 2.6)]


@pytest.fixture(scope="module")
def pickup(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    """The point mass picks up a load at 20 s (1.5 -> 2.6 kg), with and without the self-check."""
    from dataclasses import replace

    rrd = tmp_path_factory.mktemp("pickup") / "pickup.rrd"
    checked = point_mass(mode="icl").run(28.0, rrd=rrd, keep_trace=True, changes=PICKUP)
    unchecked = point_mass(mode="icl", config=replace(PointMassConfig(), self_check=False)).run(28.0, keep_trace=True, changes=PICKUP)
    return checked, unchecked, rrd


def test_the_change_is_detected_on_its_own_step_and_the_run_stays_safe(pickup) -> None:  # type: ignore[no-untyped-def]
    checked, _, _ = pickup
    s, trace = checked.summary, checked.trace
    assert s.truth_changes == [{"time": 20.0, "step": 20000, "name": "mass", "value": 2.6}]
    assert len(s.certificate_resets) == 1
    event = s.certificate_resets[0]
    assert 20.0 <= event["time"] <= 20.01 and event["residual"] > 1e3 * event["threshold"]
    assert s.barrier_violation_steps == 0 and s.infeasible_steps == 0 and s.max_barrier < 0
    # The only step where the certificate was false is the change's own step: no data of the new
    # truth exists before it; the self-check ran on that step's data.
    error = np.linalg.norm(trace.theta_hat[: trace.steps] - trace.theta_true[: trace.steps], axis=1)
    assert np.flatnonzero(error > trace.theta_ub[: trace.steps]).tolist() == [20000] == [event["step"]]
    # from the next step the filter is robust: the certificate restarted at the distance from the restarted estimate
    # (the last one projected into Theta) to Theta's farthest member, which covers any truth in Theta
    theta_set = point_mass().loop.estimator.parameter_set
    assert trace.theta_ub[20001] == theta_set.farthest_distance(theta_set.project(trace.theta_hat[20000]))
    assert trace.reset[: trace.steps].nonzero()[0].tolist() == [20000]


def test_the_estimate_recovers_within_15_seconds(pickup) -> None:  # type: ignore[no-untyped-def]
    checked, _, _ = pickup
    trace = checked.trace
    error = np.linalg.norm(trace.theta_hat[: trace.steps] - trace.theta_true[: trace.steps], axis=1)
    just_after = error[20001]
    assert just_after == pytest.approx(1.1, rel=1e-6)
    recovered = np.flatnonzero(error[20001:] < 1e-6 * just_after)
    assert recovered.size and recovered[0] < 15_000
    assert checked.summary.theta_true_final == [2.6, 0.8, 0.3] and checked.summary.theta_error_final < 1e-6


def test_without_the_self_check_the_certificate_stays_false(pickup) -> None:  # type: ignore[no-untyped-def]
    _, unchecked, _ = pickup
    s = unchecked.summary
    assert s.certificate_resets == []
    assert s.bound_violation_steps == 8000  # every step after the change
    assert s.theta_error_final > 0.1  # and the estimate never learns the new mass


def test_the_reset_is_in_the_recording(pickup) -> None:  # type: ignore[no-untyped-def]
    _, _, rrd = pickup
    cols = read_columns(rrd, ["/estimate/certificate_reset", "/estimate/bound"])
    assert np.flatnonzero(cols["/estimate/certificate_reset"][:, 0]).tolist() == [20000]
    bound = cols["/estimate/bound"]
    assert bound[19999, 0] < bound[19999, 1] and bound[20000, 0] > bound[20000, 1]  # false on the change's step
    assert bound[20001, 1] > bound[20001, 0]  # restarted


def test_a_second_run_starts_from_the_original_truth(pickup) -> None:  # type: ignore[no-untyped-def]
    scenario = point_mass(mode="oracle")
    first = scenario.run(0.5, changes=[TruthChange(0.2, "damping_x", 1.4)]).summary
    assert first.theta_true_final == [1.5, 1.4, 0.3]
    second = scenario.run(0.5).summary
    assert second.theta_true == second.theta_true_final == [1.5, 0.8, 0.3]
    assert np.array_equal(scenario.loop.safety_filter.theta_true, [1.5, 0.8, 0.3])  # the oracle followed, then came back


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (TruthChange(20.0, "mas", 2.0), r"unknown parameter 'mas'; valid: \['mass', 'damping_x', 'damping_y'\]"),
        (TruthChange(20.0, "mass", 9.0), "outside Theta=Box"),
        (TruthChange(70.0, "mass", 2.0), r"time 70 s is outside the run \(0, 60\) s"),
        (TruthChange(20.0005, "mass", 2.0), "not a whole number of physics steps"),
    ],
)
def test_bad_changes_are_refused_before_the_run(change: TruthChange, message: str, tmp_path: Path) -> None:
    rrd = tmp_path / "x.rrd"
    with pytest.raises(ConfigurationError, match=message):
        point_mass().run(60.0, rrd=rrd, changes=[change])
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("flag", "message"),
    [("20:mas=2", "unknown parameter 'mas'"), ("70:mass=2", "outside the run"), ("20:mass=9", "outside Theta"),
     ("foo", "not of the form T:NAME=VALUE")],
)
def test_bad_change_flags_exit_2_with_one_line(flag: str, message: str, tmp_path: Path) -> None:
    js = tmp_path / "s.json"
    js.write_text("{}")
    out = run_demo("point_mass.py", "--change", flag, "--summary", str(js))
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert message in out.stderr.strip().splitlines()[-1]
    assert json.loads(js.read_text()) == {}  # nothing written over


def test_change_flags_and_the_comparison_line(tmp_path: Path) -> None:
    js = tmp_path / "c.json"
    out = run_demo("paper_example.py", "--duration", "1", "--change", "0.5:theta_1=6", "--bound", "paper", "--summary", str(js))
    assert out.returncode == 0, out.stderr
    summary = json.loads(js.read_text())
    assert summary["truth_changes"] == [{"time": 0.5, "step": 500, "name": "theta_1", "value": 6.0}]
    assert summary["theta_true_final"] == [6.0, 10.0, 15.0, 20.0]
    assert "truth     t=0.5 s: theta_1 -> 6" in out.stdout


@pytest.mark.parametrize("mode", ["icl", "robust"])
def test_a_truth_farther_than_vartheta_bar_from_the_estimate_keeps_the_certificate_and_the_safe_set(mode: str) -> None:
    """The paper example's theta_1 moved from 5 to -30 at 6 s: still in Theta (the ball of radius 43), but 36 from the
    estimate there and 41.5 from theta_hat_0, more than vartheta_bar = 22. The certificate used to restart at
    vartheta_bar, was false on every step after (10299 restarts in 20 s) and the icl filter left the safe set on 3597
    steps (max h 1.67). Restarted at Theta's farthest distance it is false on the change's step only, the self-check
    restarts once, and h <= 0 on every step."""
    from iclsafe.scenarios import paper_example

    scenario = paper_example(mode)
    result = scenario.run(20.0, keep_trace=True, changes=[TruthChange(6.0, "theta_1", -30.0)])
    trace, n = result.trace, result.trace.steps
    assert n == 20000 and result.summary.status == "completed"
    assert trace.reset[:n].nonzero()[0].tolist() == [6000]
    error = np.linalg.norm(trace.theta_hat[:n] - trace.theta_true[:n], axis=1)
    assert np.flatnonzero(error > trace.theta_ub[:n]).tolist() == [6000]  # (the change's own step: no data of it yet)
    assert trace.h[:n].max() < 0.0 and result.summary.barrier_violation_steps == 0
    theta_set = scenario.loop.estimator.parameter_set
    assert trace.theta_ub[6001] == theta_set.farthest_distance(theta_set.project(trace.theta_hat[6000]))
    assert trace.theta_ub[6001] > 43.0  # (the ball's radius plus how far the estimate is from its centre)
