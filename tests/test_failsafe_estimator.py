"""Issue 9: the estimator refuses non-finite data, bad shapes and unsound gains; it never becomes NaN."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from iclsafe import ConfigurationError
from iclsafe.estimator import ICLEstimator, steps_in
from iclsafe.estimator.icl import MAX_GAIN_STEP
from iclsafe.parameters import Box

THETA = np.array([1.5, 0.8, 0.3])
STEPS = 600


def make_estimator(gain: float = 5.0, dt: float = 0.01) -> ICLEstimator:
    return ICLEstimator(
        n_equations=2, dt=dt, window=0.05, sample_period=0.02, gain=gain,
        theta_hat_0=[2.0, 0.75, 0.75], parameter_set=Box([1.0, 0.0, 0.0], [3.0, 1.5, 1.5]),
    )


def data(k: int) -> tuple[np.ndarray, np.ndarray]:
    """Exact, persistently exciting data: z_k = Y_k theta."""
    t = 0.01 * k
    Y = 0.01 * np.array([[math.sin(t), math.cos(2 * t), 0.0], [math.cos(t), 0.0, math.sin(3 * t) + 1.1]])
    return Y, Y @ THETA


@settings(max_examples=60, deadline=None)
@given(
    faults=st.dictionaries(
        st.integers(0, STEPS - 1),
        st.tuples(st.sampled_from(["Y", "z"]), st.integers(0, 5), st.sampled_from([math.nan, math.inf, -math.inf])),
        max_size=40,
    )
)
def test_random_nan_inf_injection_is_skipped_and_counted(faults: dict[int, tuple[str, int, float]]) -> None:
    """Every injected fault is counted, the estimate and certificate stay finite, and a refused
    increment acts exactly like a zero increment (0 = 0 theta), so the rest of the data still counts."""
    faulty, reference = make_estimator(), make_estimator()
    for k in range(STEPS):
        Y, z = data(k)
        if k in faults:
            where, index, value = faults[k]
            Yb, zb = Y.copy(), z.copy()
            if where == "Y":
                Yb.flat[index] = value
            else:
                zb[index % 2] = value
            assert faulty.update(Yb, zb).accepted is False
            reference.update(np.zeros_like(Y), np.zeros_like(z))
        else:
            assert faulty.update(Y, z).accepted is True
            reference.update(Y, z)
        assert np.isfinite(faulty.theta_hat).all()
        assert math.isfinite(faulty.theta_ub) and faulty.theta_ub >= 0.0
    assert faulty.rejected_increments == len(faults)
    assert faulty.first_rejected_step == (min(faults) if faults else None)
    np.testing.assert_array_equal(faulty.theta_hat, reference.theta_hat)
    assert faulty.theta_ub == reference.theta_ub
    assert np.linalg.norm(faulty.theta_hat - THETA) <= faulty.theta_ub  # the certificate still holds


def test_reset_clears_the_fault_counters() -> None:
    est = make_estimator()
    Y, z = data(0)
    est.update(Y, np.array([math.nan, 0.0]))
    assert est.rejected_increments == 1 and est.first_rejected_step == 0
    est.reset()
    assert est.rejected_increments == 0 and est.first_rejected_step is None


def test_data_whose_squares_overflow_are_refused() -> None:
    est = make_estimator()
    Y, z = data(0)
    assert est.update(Y * 1e200, z * 1e200).accepted is False
    assert est.rejected_increments == 1
    for k in range(1, 100):
        est.update(*data(k))
    assert np.isfinite(est.gram).all() and np.isfinite(est.theta_hat).all()


def test_finite_increments_whose_sums_overflow_drop_the_sample() -> None:
    est = make_estimator()
    big = 1e154  # each increment's square is finite, the sums built from a window of them are not
    for k in range(200):
        Y, z = data(k)
        assert est.update(Y * big, z * big).accepted is True
    assert est.rejected_increments == 0 and est.rejected_samples >= 1
    assert np.isfinite(est.gram).all() and np.isfinite(est.theta_hat).all() and math.isfinite(est.theta_ub)


@pytest.mark.parametrize(
    ("Y", "z", "message"),
    [
        (np.zeros((2, 2)), np.zeros(2), r"Y of shape \(2, 3\) and z of shape \(2,\), got \(2, 2\) and \(2,\)"),
        (np.zeros((2, 3)), np.float64(0.0), r"got \(2, 3\) and \(\)"),
        (np.zeros((2, 3)), np.zeros(3), r"got \(2, 3\) and \(3,\)"),
        ([[0.0] * 3] * 2, np.zeros(2), r"got list and \(2,\)"),
    ],
)
def test_wrong_shapes_name_both_shapes(Y, z, message: str) -> None:  # type: ignore[no-untyped-def]
    est = make_estimator()
    with pytest.raises(ConfigurationError, match=message):
        est.update(Y, z)
    assert est.rejected_increments == 0


def test_gain_bounded_where_the_arithmetic_is_sound() -> None:
    dt = 0.001
    with pytest.raises(ConfigurationError) as err:
        make_estimator(gain=1e12, dt=dt)
    message = str(err.value)
    assert "k_CL*dt=1e+09 exceeds 1/sqrt(eps)=6.71e+07" in message and "use k_CL <= 6.71e+10" in message
    assert "\n" not in message
    make_estimator(gain=MAX_GAIN_STEP / dt * 0.999, dt=dt)  # just inside the limit is accepted


@pytest.mark.parametrize("gain", [np.float32(5.0), np.int64(5), np.float64(5.0)])
def test_numpy_gains_accepted(gain) -> None:  # type: ignore[no-untyped-def]
    assert make_estimator(gain=gain).gain == 5.0


@pytest.mark.parametrize("gain", [True, np.bool_(True), "5", None, math.nan, -1.0])
def test_bad_gains_refused(gain) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ConfigurationError, match="gain"):
        make_estimator(gain=gain)


@pytest.mark.parametrize(
    ("duration", "steps"),
    [(np.float32(0.5), 500), (np.int64(2), 2000), (np.float64(0.25), 250), (np.float32(0.3), 300), (3, 3000)],
)
def test_numpy_durations_accepted(duration, steps: int) -> None:  # type: ignore[no-untyped-def]
    assert steps_in(duration, 0.001, "duration") == steps


@pytest.mark.parametrize("duration", [True, False, np.bool_(True), "1", None, math.inf, math.nan, -1.0])
def test_bool_and_non_numbers_refused_as_durations(duration) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ConfigurationError, match="duration must be positive and finite"):
        steps_in(duration, 0.001, "duration")


def test_update_returns_the_self_check_restart_as_an_event() -> None:
    """Data of another truth: the step that shows it returns a reset event whose residual breaks its
    threshold, the same numbers the estimator records; the other steps return plain accepted events."""
    est = make_estimator()
    events = [est.update(*data(k)) for k in range(300)]
    assert all(e.accepted and not e.reset for e in events) and est.theta_ub < est.vartheta_bar
    Y, _ = data(300)
    before = est.theta_hat
    event = est.update(Y, Y @ (THETA + np.array([1.0, 0.0, 0.0])) + 1.0)
    assert event.accepted and event.reset
    assert event.reset_residual is not None and event.reset_threshold is not None
    assert event.reset_residual > event.reset_threshold > 0.0
    assert est.resets[-1]["residual"] == event.reset_residual and est.resets[-1]["threshold"] == event.reset_threshold
    # restarted: the certificate Theta gives around the projected estimate (not vartheta_bar, which is about theta_hat_0)
    theta_set = est.parameter_set
    assert est.theta_ub == pytest.approx(theta_set.farthest_distance(theta_set.project(before)), rel=1e-9)
