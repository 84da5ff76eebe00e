"""The ICL estimator: exact discretisation, the certificate of Lemma 1, convergence, validation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from iclsafe import ConfigurationError
from iclsafe.estimator import ICLEstimator
from iclsafe.parameters import Ball, Box
from iclsafe.scenarios import point_mass


def make_estimator(**kw):  # type: ignore[no-untyped-def]
    args = dict(
        n_equations=2, dt=1e-3, window=0.02, sample_period=0.005, gain=5.0,
        theta_hat_0=[2.0, 1.0, 1.0], parameter_set=Box([0.5, 0.0, 0.0], [4.0, 2.0, 2.0]),
    )
    args.update(kw)
    return ICLEstimator(**args)


def synthetic_increments(rng: np.random.Generator, n: int, theta: np.ndarray, n_eq: int = 2):  # type: ignore[no-untyped-def]
    """Exact data z_k = Y_k theta from smooth random regressors."""
    t = np.arange(n) * 1e-3
    freqs = rng.uniform(0.5, 3.0, size=(n_eq, theta.size))
    phases = rng.uniform(0, 2 * np.pi, size=(n_eq, theta.size))
    Y = 1e-2 * np.sin(freqs[None] * t[:, None, None] * 2 * np.pi + phases[None])
    z = np.einsum("kij,j->ki", Y, theta)
    return Y, z


def test_certificate_holds_at_every_step_and_lambda_min_is_monotone() -> None:
    rng = np.random.default_rng(3)
    theta = np.array([1.7, 0.4, 1.3])
    est = make_estimator()
    Y, z = synthetic_increments(rng, 8000, theta)
    lam_prev, errors, bounds = 0.0, [], []
    for k in range(len(Y)):
        errors.append(np.linalg.norm(theta - est.theta_hat))
        bounds.append(est.theta_ub)
        est.update(Y[k], z[k])
        assert est.lambda_min >= lam_prev
        lam_prev = est.lambda_min
    errors, bounds = np.array(errors), np.array(bounds)
    assert np.all(errors <= bounds), f"certificate fails at {np.flatnonzero(errors > bounds)[:5]}"
    assert bounds[0] == pytest.approx(Box([0.5, 0.0, 0.0], [4.0, 2.0, 2.0]).diameter)
    assert est.lambda_min > 0
    assert errors[-1] <= 1e-9 * errors[0]  # converged
    assert np.linalg.norm(theta - est.theta_hat) <= est.theta_ub


def test_theta_ub_is_eq10_until_the_round_off_floor() -> None:
    """With data_tolerance=0 the certificate is vartheta_bar * exp(-k_CL * sum lambda_min dt) (eq. 10)."""
    rng = np.random.default_rng(4)
    theta = np.array([1.0, 0.5, 0.7])
    est = make_estimator(data_tolerance=0.0, gain=0.5)
    Y, z = synthetic_increments(rng, 3000, theta)
    integral = 0.0
    for k in range(len(Y)):
        expected = est.vartheta_bar * np.exp(-est.gain * integral)
        # Only rounding terms (~1e-13 per step) separate the two.
        assert expected <= est.theta_ub <= expected + 1e-9
        integral += est.lambda_min * est.dt
        est.update(Y[k], z[k])
    assert est.theta_ub < 0.5 * est.vartheta_bar  # it did decay


def test_update_is_the_exact_solution_of_eq7() -> None:
    """One step equals a fine RK4 integration of theta_hat' = k (r - S theta_hat) (a second implementation)."""
    rng = np.random.default_rng(5)
    theta = np.array([1.2, 0.3, 1.8])
    est = make_estimator(gain=40.0)
    Y, z = synthetic_increments(rng, 400, theta)
    for k in range(len(Y)):
        est.update(Y[k], z[k])
    S, r, k_cl = est.gram, est.moment, est.gain
    x = est.theta_hat
    f = lambda th: k_cl * (r - S @ th)  # noqa: E731
    h = est.dt / 2000
    y = x.copy()
    for _ in range(2000):
        a = f(y); b = f(y + h / 2 * a); c = f(y + h / 2 * b); d = f(y + h * c)  # noqa: E702
        y = y + h / 6 * (a + 2 * b + 2 * c + d)
    est.update(np.zeros((2, 3)), np.zeros(2))  # no new sample this step: pure propagation
    np.testing.assert_allclose(est.theta_hat, y, rtol=1e-10, atol=1e-12)


def test_stiff_gain_is_stable() -> None:
    """k_CL lambda_max dt far above 2 (explicit Euler would diverge) still converges monotonically, up to the rounding
    the gain amplifies: along a direction the stack has not excited yet the update's weight is ``k_CL dt`` itself, on
    ``V^T r`` that is zero up to ``~p eps ||r||`` (``MAX_GAIN_STEP``'s docstring), so a step may add
    ``8 p eps k_CL dt ||r||`` (here 6.6e-10) to the error; measured 7e-12 per step on the first
    window's rank-2 stack."""
    rng = np.random.default_rng(6)
    theta = np.array([2.5, 1.5, 0.2])
    est = make_estimator(gain=1e9)
    Y, z = synthetic_increments(rng, 3000, theta)
    previous = np.inf
    for k in range(len(Y)):
        est.update(Y[k], z[k])
        err = np.linalg.norm(theta - est.theta_hat)
        rounding = 8 * 3 * np.finfo(float).eps * est.gain * est.dt * np.linalg.norm(est.moment)
        assert err <= previous * (1 + 1e-12) + 1e-13 + rounding
        previous = err
    assert previous < 1e-9


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    gain=st.floats(0.1, 1e4),
    theta=st.tuples(st.floats(0.6, 3.9), st.floats(0.0, 2.0), st.floats(0.0, 2.0)),
)
def test_certificate_property(seed: int, gain: float, theta: tuple[float, float, float]) -> None:
    rng = np.random.default_rng(seed)
    th = np.array(theta)
    est = make_estimator(gain=gain)
    Y, z = synthetic_increments(rng, 1500, th)
    for k in range(len(Y)):
        assert np.linalg.norm(th - est.theta_hat) <= est.theta_ub
        est.update(Y[k], z[k])
    assert np.linalg.norm(th - est.theta_hat) <= est.theta_ub


def test_closed_loop_certificate_and_convergence() -> None:
    """On the MuJoCo point mass: ||theta_tilde_k|| <= theta_UB_k at every step, lambda_min monotone, theta_hat -> theta."""
    scenario = point_mass()
    result = scenario.run(20.0)
    trace = result.trace
    error = trace.theta_error(scenario.theta_true)
    assert np.all(error <= trace.theta_ub[: trace.steps])
    assert np.all(np.diff(trace.lambda_min[: trace.steps]) >= 0)
    assert result.summary.theta_error_final <= 1e-6 * result.summary.theta_error_initial


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (dict(gain=0.0), "gain (k_CL) must be positive"),
        (dict(gain=-1.0), "gain (k_CL) must be positive"),
        (dict(window=0.0), "window (Delta t) must be positive"),
        (dict(window=-0.5), "window (Delta t) must be positive"),
        (dict(window=0.0105), "not a whole number of physics steps"),
        (dict(sample_period=0.0), "sample_period (T_s) must be positive"),
        (dict(dt=0.0), "dt must be positive"),
        (dict(theta_hat_0=[9.0, 1.0, 1.0]), "theta_hat_0=[9.0, 1.0, 1.0] lies outside Theta"),
        (dict(theta_hat_0=[1.0, 1.0]), "theta_hat_0 must have shape (3,)"),
        (dict(vartheta_bar=0.0), "vartheta_bar must be positive"),
        (dict(data_tolerance=-1.0), "data_tolerance must be >= 0"),
    ],
)
def test_bad_settings_are_named(change: dict, message: str) -> None:
    with pytest.raises(ConfigurationError) as err:
        make_estimator(**change)
    assert message in str(err.value)


def test_ball_parameter_set() -> None:
    ball = Ball(radius=11.0, center=[5.0, 10.0, 15.0, 20.0])
    assert ball.diameter == 22.0
    assert ball.contains([5.0, 10.0, 15.0, 31.0]) and not ball.contains([5.0, 10.0, 15.0, 31.1])
    phi = np.array([[1.0, -2.0, 0.5, 0.0]])
    assert ball.support(phi)[0] == pytest.approx(phi[0] @ ball.center + 11.0 * np.linalg.norm(phi))


@pytest.mark.parametrize("scale", [1e-4, 1e3])
def test_rate_gain_is_scale_free(scale: float) -> None:
    """With rate=R (k_CL = R N / lambda_max(S)), data scaled by any factor gives the same estimates and certificate.

    A fixed k_CL does not: its rate k_CL lambda(S) scales with the square of the data, so the
    gain that learns in 0.1 s on the unscaled data learns nothing in 3 s on data 1e4 times smaller.
    """
    rng = np.random.default_rng(7)
    theta = np.array([1.7, 0.4, 1.3])
    Y, z = synthetic_increments(rng, 3000, theta)
    plain = make_estimator(gain=None, rate=40.0, data_tolerance=0.0)
    scaled = make_estimator(gain=None, rate=40.0, data_tolerance=0.0)
    for k in range(Y.shape[0]):
        plain.update(Y[k], z[k])
        scaled.update(scale * Y[k], scale * z[k])
        if k % 250 == 0:
            np.testing.assert_allclose(scaled.theta_hat, plain.theta_hat, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(scaled.theta_hat, plain.theta_hat, rtol=1e-9, atol=1e-12)
    assert scaled.theta_ub == pytest.approx(plain.theta_ub, rel=1e-6)
    assert np.linalg.norm(plain.theta_hat - theta) < 1e-6  # it learns


def test_a_fixed_gain_is_not_scale_free() -> None:
    rng = np.random.default_rng(7)
    theta = np.array([1.7, 0.4, 1.3])
    Y, z = synthetic_increments(rng, 3000, theta)
    errors = []
    for scale in (1.0, 1e-4):
        est = make_estimator(gain=5.0e4, data_tolerance=0.0)
        for k in range(Y.shape[0]):
            est.update(scale * Y[k], scale * z[k])
        errors.append(float(np.linalg.norm(est.theta_hat - theta)))
    assert errors[0] < 1e-9 and errors[1] > 0.1


def test_gain_and_rate_are_exclusive() -> None:
    with pytest.raises(ConfigurationError, match="exactly one of gain"):
        make_estimator(gain=1.0, rate=2.0)
    with pytest.raises(ConfigurationError, match="rate must be positive"):
        make_estimator(gain=None, rate=-1.0)


def test_a_sample_sets_the_matrix_exponential_of_the_stack() -> None:
    """After a sample the step's update is ``A = expm(-k_CL dt S)`` and ``c = (I - A) S^-1 r`` (scipy's ``expm`` and a
    solve: a second implementation of the sample's eigendecomposition), and ``S``, ``r`` are the window sums' stack."""
    from scipy.linalg import expm

    rng = np.random.default_rng(11)
    theta = np.array([1.4, 0.2, 1.1])
    est = make_estimator(gain=30.0)
    Y, z = synthetic_increments(rng, 200, theta)
    S, r = np.zeros((3, 3)), np.zeros(3)
    W, T = est.window_steps, est.sample_steps
    for k in range(len(Y)):
        est.update(Y[k], z[k])
        if k + 1 >= W and (k + 1 - W) % T == 0:  # (a window closed on the grid: the sample just taken)
            Ycal, zcal = Y[k + 1 - W : k + 1].sum(axis=0), z[k + 1 - W : k + 1].sum(axis=0)
            S, r = S + Ycal.T @ Ycal, r + Ycal.T @ zcal
    assert est.n_samples == (len(Y) - W) // T + 1 == 37
    np.testing.assert_allclose(est.gram, S, rtol=1e-13)
    np.testing.assert_allclose(est.moment, r, rtol=1e-13)
    A = expm(-est.gain * est.dt * S)
    np.testing.assert_allclose(est._A, A, rtol=0, atol=1e-13)
    np.testing.assert_allclose(est._c, np.linalg.solve(S, (np.eye(3) - A) @ r), rtol=1e-9, atol=1e-14)
    assert est.lambda_min <= np.linalg.eigvalsh(S)[0] and est.lambda_min >= 0.99 * np.linalg.eigvalsh(S)[0] > 0


def test_a_transported_set_kept_by_the_user_does_not_move_when_the_estimator_samples() -> None:
    """The estimator's sample writes its arrays in place; the sets it gave out are copies."""
    rng = np.random.default_rng(12)
    est = make_estimator()
    Y, z = synthetic_increments(rng, 60, np.array([1.0, 1.0, 1.0]))
    for k in range(25):
        est.update(Y[k], z[k])
    kept = est.transported_set()
    before = (kept.basis.copy(), kept.decay.copy(), kept.anchor.copy())
    samples = est.n_samples
    for k in range(25, 60):
        est.update(Y[k], z[k])
    assert est.n_samples > samples
    assert not np.array_equal(est.transported_set().basis, before[0])
    for x, y in zip((kept.basis, kept.decay, kept.anchor), before):
        assert np.array_equal(x, y)
