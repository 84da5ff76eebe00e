"""The safety filter: soundness of theta_con, the QP against closed forms, infeasibility handling."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from iclsafe import ConfigurationError, NoSolutionFound
from iclsafe.dynamics import BoundContext, ConstraintRows, RowBuilder, StepRows
from iclsafe.filter import FilterTuning, SafetyFilter, icl_bound, oracle_bound, robust_bound
from iclsafe.parameters import Ball, Box
from iclsafe.scenarios import point_mass

BOX = Box([1.0, 0.0, 0.0], [3.0, 1.5, 1.5])


def rows(a, phi=None, c=None):  # type: ignore[no-untyped-def]
    a = np.atleast_2d(np.asarray(a, dtype=float))
    d = a.shape[0]
    phi = np.zeros((d, 3)) if phi is None else np.atleast_2d(phi)
    c = np.zeros(d) if c is None else np.asarray(c, dtype=float)
    return ConstraintRows(a=a, phi=phi, c=c, h=np.zeros(d), psi=np.zeros(d), y=np.zeros(2), target=np.zeros(d), remainder=np.zeros(d))


def unit_direction(rng: np.random.Generator, p: int) -> np.ndarray:
    v = rng.normal(size=p)
    return v / np.linalg.norm(v)


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), ub=st.floats(0.0, 5.0), d=st.integers(1, 6))
def test_theta_con_is_sound_for_every_theta_it_cannot_exclude(seed: int, ub: float, d: int) -> None:
    """theta_con_i >= phi_i^T theta for theta_true and any theta in Theta within theta_UB of theta_hat."""
    rng = np.random.default_rng(seed)
    phi = rng.normal(scale=rng.uniform(0.1, 10.0), size=(d, 3))
    theta_true = rng.uniform(BOX.lower, BOX.upper)
    theta_hat = theta_true + ub * rng.uniform(0, 1) * unit_direction(rng, 3)  # consistent: ||theta_true - theta_hat|| <= ub
    bound = icl_bound(phi, BOX, theta_hat, ub)
    candidates = [theta_true] + [
        theta_hat + ub * rng.uniform(0, 1) ** (1 / 3) * unit_direction(rng, 3) for _ in range(200)
    ]
    candidates = [t for t in candidates if BOX.contains(t)]
    assert candidates, "theta_true is always a candidate"
    for theta in candidates:
        assert np.all(phi @ theta <= bound + 1e-9 * (1 + np.abs(phi @ theta)))
    # and the bound is never worse than the robust one, and equals phi theta at ub = 0
    assert np.all(bound <= robust_bound(phi, BOX) + 1e-12)
    np.testing.assert_allclose(icl_bound(phi, BOX, theta_true, 0.0), np.minimum(phi @ theta_true, robust_bound(phi, BOX)))


def test_robust_bound_is_the_support_function() -> None:
    rng = np.random.default_rng(2)
    phi = rng.normal(size=(5, 3))
    corners = np.array([[a, b, c] for a in BOX.lower[:1].tolist() + BOX.upper[:1].tolist()
                        for b in (BOX.lower[1], BOX.upper[1]) for c in (BOX.lower[2], BOX.upper[2])])
    np.testing.assert_allclose(robust_bound(phi, BOX), (phi @ corners.T).max(axis=1))
    ball = Ball(43.0, dim=3)
    np.testing.assert_allclose(ball.support(phi), 43.0 * np.linalg.norm(phi, axis=1))
    np.testing.assert_allclose(oracle_bound(phi, np.array([1.0, 2.0, 3.0])), phi @ [1.0, 2.0, 3.0])


@pytest.mark.parametrize("solver", ["piqp", "qpsolvers:piqp"])
def test_one_row_qp_is_the_closed_form_projection(solver: str) -> None:
    """min ||u - u_nom||^2 s.t. a^T u <= b is u_nom - max(0, a^T u_nom - b) a / ||a||^2."""
    rng = np.random.default_rng(3)
    filt = SafetyFilter(BOX, [-np.inf] * 3, [np.inf] * 3, mode="oracle", theta_true=[2.0, 1.0, 1.0], solver=solver)
    for _ in range(100):
        a = rng.normal(size=3)
        u_nom = rng.normal(scale=3.0, size=3)
        c = rng.normal()
        b = -c  # phi = 0, so theta_con = 0 and the row is a u + c <= 0
        result = filt(rows(a, c=[c]), u_nom, np.zeros(3), 0.0)
        expected = u_nom - max(0.0, a @ u_nom - b) / (a @ a) * a
        np.testing.assert_allclose(result.u, expected, atol=1e-6)
        assert result.active == (a @ u_nom > b + 1e-6)
        assert not result.infeasible


def test_box_only_qp_clips_the_nominal() -> None:
    filt = SafetyFilter(BOX, [-1.0, -1.0], [1.0, 1.0], mode="robust")
    result = filt(rows([[0.0, 0.0]]), np.array([3.0, -0.5]), BOX.center, 1.0)
    np.testing.assert_allclose(result.u, [1.0, -0.5], atol=1e-7)
    assert not result.active  # clipping to the actuator limits is not a filter intervention


def test_persistent_piqp_and_qpsolvers_agree_on_random_qps() -> None:
    rng = np.random.default_rng(4)
    fast = SafetyFilter(BOX, [-5.0] * 2, [5.0] * 2, mode="icl", solver="piqp")
    slow = SafetyFilter(BOX, [-5.0] * 2, [5.0] * 2, mode="icl", solver="qpsolvers:piqp")
    for _ in range(100):
        r = rows(rng.normal(size=(4, 2)), phi=rng.normal(size=(4, 3)))
        u_nom = rng.normal(scale=4.0, size=2)
        theta_hat, ub = rng.uniform(BOX.lower, BOX.upper), rng.uniform(0, 1)
        a, b = fast(r, u_nom, theta_hat, ub), slow(r, u_nom, theta_hat, ub)
        assert a.infeasible == b.infeasible
        np.testing.assert_allclose(a.u, b.u, atol=1e-5)
        if not a.infeasible:
            problem = fast.build(r, u_nom, theta_hat, ub)
            assert problem.violation(a.u) <= 1e-7


def test_rows_with_no_common_solution_are_relaxed_and_reported() -> None:
    """u1 <= -1 and -u1 <= -1 cannot both hold: the relaxed QP is applied, both rows get slack."""
    filt = SafetyFilter(BOX, [-10.0, -10.0], [10.0, 10.0], mode="robust")
    r = rows([[1.0, 0.0], [-1.0, 0.0]], c=[1.0, 1.0])
    result = filt(r, np.array([0.3, 2.0]), BOX.center, 1.0)
    assert result.infeasible
    assert np.all(result.slack > 0.5)  # each row needs ~1 of slack (total violation 2 split evenly)
    assert result.slack.sum() == pytest.approx(2.0, abs=1e-4)
    assert result.u[0] == pytest.approx(0.0, abs=1e-4)  # the least-violating compromise
    assert result.u[1] == pytest.approx(2.0, abs=1e-4)  # untouched direction keeps the nominal
    assert np.all(np.abs(result.u) <= 10.0)


def test_infeasible_can_raise_with_the_problem() -> None:
    filt = SafetyFilter(BOX, [-10.0, -10.0], [10.0, 10.0], mode="robust", tuning=FilterTuning(on_infeasible="raise"))
    r = rows([[1.0, 0.0], [-1.0, 0.0]], c=[1.0, 1.0])
    with pytest.raises(NoSolutionFound) as err:
        filt(r, np.array([0.3, 2.0]), BOX.center, 1.0)
    assert err.value.problem.G.shape == (2, 2)
    assert "no solution" in str(err.value)


def test_actuator_limits_make_a_row_infeasible() -> None:
    """a^T u <= -30 with |u| <= 10: infeasible only because of the limits; relaxed u sits on the limit."""
    filt = SafetyFilter(BOX, [-10.0, -10.0], [10.0, 10.0], mode="robust")
    result = filt(rows([[1.0, 1.0]], c=[30.0]), np.zeros(2), BOX.center, 1.0)
    assert result.infeasible
    np.testing.assert_allclose(result.u, [-10.0, -10.0], atol=1e-5)
    assert result.slack[0] == pytest.approx(10.0, abs=1e-4)


def test_filter_settings_are_validated() -> None:
    with pytest.raises(ConfigurationError, match="mode 'fast' is not one of"):
        SafetyFilter(BOX, [-1.0], [1.0], mode="fast")
    with pytest.raises(ConfigurationError, match="needs theta_true"):
        SafetyFilter(BOX, [-1.0], [1.0], mode="oracle")
    with pytest.raises(ConfigurationError, match=r"'no_such_solver' is neither registered nor an installed qpsolvers solver; valid: \[.*'piqp'"):
        SafetyFilter(BOX, [-1.0], [1.0], solver="no_such_solver")
    with pytest.raises(ConfigurationError, match="on_infeasible"):
        SafetyFilter(BOX, [-1.0], [1.0], tuning=FilterTuning(on_infeasible="ignore"))


def test_closed_loop_bounds_are_sound_and_the_applied_input_satisfies_the_true_rows() -> None:
    """On every step of a real run: theta_con_k >= phi_k^T theta_true, and a_k^T u_k + phi_k^T theta_true + c_k <= 0."""
    scenario = point_mass(mode="icl")
    filt = scenario.loop.safety_filter
    theta = scenario.theta_true
    seen: list[tuple[ConstraintRows, np.ndarray, np.ndarray, bool]] = []
    solve = filt.__call__

    def spy(rows, u_nom, theta_hat, theta_ub, transported=None):  # type: ignore[no-untyped-def]
        result = solve(rows, u_nom, theta_hat, theta_ub, transported)
        seen.append((result.rows, result.theta_con, result.u, result.infeasible))
        return result

    scenario.loop.safety_filter = _Calls(filt, spy)  # type: ignore[assignment]
    scenario.run(12.0)
    assert len(seen) == 12000
    for rows_k, theta_con, u, infeasible in seen:
        true_term = rows_k.phi @ theta
        assert np.all(theta_con >= true_term - 1e-9 * (1 + np.abs(true_term)))
        assert not infeasible
        assert np.all(rows_k.a @ u + true_term + rows_k.c <= 1e-6 * (1 + np.abs(true_term)))


class _Calls:
    """The filter with its call replaced (for spying on every step)."""

    def __init__(self, filt: SafetyFilter, call) -> None:  # type: ignore[no-untyped-def]
        self._filt, self._call = filt, call

    def __call__(self, *args):  # type: ignore[no-untyped-def]
        return self._call(*args)

    def __getattr__(self, name: str):  # type: ignore[no-untyped-def]
        return getattr(self._filt, name)


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), log_scale=st.floats(-5.0, 7.0))
def test_badly_scaled_infeasible_rows_never_make_the_filter_fail(seed: int, log_scale: float) -> None:
    """Rows with ||a_i|| ~ 1e-5 .. 1e7 and no common solution: the step completes, counted infeasible.

    (Before the rows were scaled, about half of such cases made the relaxed QP fail in PIQP.)
    """
    rng = np.random.default_rng(seed)
    d = 4
    scale = 10 ** (log_scale + rng.uniform(-1.0, 1.0, size=(d, 1)))
    a = rng.normal(size=(d, 2)) * scale
    c = rng.normal(size=d) * scale[:, 0] * 20
    filt = SafetyFilter(BOX, [-10.0, -10.0], [10.0, 10.0], mode="robust")
    result = filt(rows(a, c=c), rng.normal(size=2), BOX.center, 1.0)
    assert np.all(np.abs(result.u) <= 10.0)
    problem = filt.build(rows(a, c=c), rng.normal(size=2), BOX.center, 1.0)
    violation = a @ result.u + c
    if result.infeasible:
        np.testing.assert_allclose(result.slack, np.maximum(violation, 0.0), rtol=1e-9, atol=1e-12 * float(scale.max()))
        assert result.status in ("relaxed", "fallback")
    else:
        assert np.all(violation <= 1e-6 * scale[:, 0] * (1 + np.abs(c) / scale[:, 0]))
    assert problem.G.shape == (d, 2) and np.allclose(np.linalg.norm(problem.G, axis=1), 1.0)


def test_fallback_input_minimises_the_worst_violation_without_a_solver() -> None:
    """Two opposite rows u1 >= 3 and u1 <= -1 in |u| <= 10: the least worst violation is at u1 = 1 (2 each);
    with a third row u2 <= -20 outside the box, the box limits it to u2 = -10 (violation 10 wins)."""
    from iclsafe.filter import least_violation_input

    G = np.array([[-1.0, 0.0], [1.0, 0.0]])
    h = np.array([-3.0, -1.0])
    u = least_violation_input(G, h, np.array([-10.0, -10.0]), np.array([10.0, 10.0]), np.array([8.0, 4.0]))
    assert float(np.max(G @ u - h)) == pytest.approx(2.0, abs=1e-9) and u[0] == pytest.approx(1.0, abs=1e-9)
    G3, h3 = np.vstack([G, [0.0, 1.0]]), np.r_[h, -20.0]
    u = least_violation_input(G3, h3, np.array([-10.0, -10.0]), np.array([10.0, 10.0]), np.zeros(2))
    assert float(np.max(G3 @ u - h3)) == pytest.approx(10.0, abs=1e-9) and u[1] == pytest.approx(-10.0)
    assert least_violation_input(np.zeros((0, 2)), np.zeros(0), -np.ones(2), np.ones(2), np.array([3.0, 0.5])).tolist() == [1.0, 0.5]


def test_fallback_input_that_can_meet_the_rows_moves_no_further_than_it_must() -> None:
    """Feasible rows: the start when it meets them, else the nearest input that does (not the deepest one:
    the least-violation program alone went to the box's corner, 1e3 from a start, into rows left out as faults)."""
    from iclsafe.filter import least_violation_input

    G = np.array([[1.0, 0.0], [0.0, -1.0]])  # u1 <= 2, u2 >= -1
    b = np.array([2.0, 1.0])
    lb, ub = np.full(2, -1e3), np.full(2, 1e3)
    start = np.array([0.5, 3.0])
    np.testing.assert_array_equal(least_violation_input(G, b, lb, ub, start), start)
    u = least_violation_input(G, b, lb, ub, np.array([5.0, -4.0]))  # both rows violated: the nearest point meeting both
    np.testing.assert_allclose(u, [2.0, -1.0], atol=1e-9)
    u = least_violation_input(G, b, np.full(2, -np.inf), np.full(2, np.inf), np.array([5.0, 7.0]))  # no limits
    np.testing.assert_allclose(u, [2.0, 7.0], atol=1e-9)


def test_a_registered_back_end_is_used_by_name_and_sees_the_fixed_cost_once() -> None:
    """register_backend: the filter builds it by name, calls setup(P) once with P = I, then solve(q, G, b, lb, ub) per QP."""
    from iclsafe.filter import PersistentPiqp, available_backends, make_backend, register_backend

    calls: dict[str, int] = {"setup": 0, "solve": 0}

    class Counting(PersistentPiqp):
        name = "counting"

        def setup(self, P):  # type: ignore[no-untyped-def]
            calls["setup"] += 1
            np.testing.assert_array_equal(P, np.eye(2))
            super().setup(P)

        def solve(self, q, G, b, lb, ub):  # type: ignore[no-untyped-def]
            calls["solve"] += 1
            return super().solve(q, G, b, lb, ub)

    register_backend("counting", Counting)
    assert "counting" in available_backends() and isinstance(make_backend("counting"), Counting)
    filt = SafetyFilter(BOX, [-10.0, -10.0], [10.0, 10.0], mode="robust", solver="counting")
    reference = SafetyFilter(BOX, [-10.0, -10.0], [10.0, 10.0], mode="robust", solver="piqp")
    for k in range(3):
        r = rows([[1.0, 0.5], [-0.2, 1.0]], c=[1.0 + k, -0.5])
        u_nom = np.array([4.0, 3.0])
        np.testing.assert_allclose(filt(r, u_nom, BOX.center, 1.0).u, reference(r, u_nom, BOX.center, 1.0).u, atol=1e-12)
    assert calls == {"setup": 1, "solve": 3}
    with pytest.raises(ConfigurationError, match="non-empty string without ':'"):
        register_backend("a:b", Counting)


def test_a_failing_solver_falls_back_and_counts_the_step_infeasible() -> None:
    """If the solver fails on the relaxed QP too, the least-violation input is applied, not an exception."""
    from iclsafe.filter import QPBackend

    class Broken(QPBackend):
        name = "broken"

        def solve(self, q, G, b, lb, ub):  # type: ignore[no-untyped-def]
            return None, "broken"

    filt = SafetyFilter(BOX, [-10.0, -10.0], [10.0, 10.0], mode="robust", solver=Broken())
    assert filt.solver == "broken"
    result = filt(rows([[1.0, 0.0], [-1.0, 0.0]], c=[1.0, 1.0]), np.array([0.3, 2.0]), BOX.center, 1.0)
    assert result.infeasible and result.status == "fallback"
    assert result.u[0] == pytest.approx(0.0, abs=0.05)
    np.testing.assert_allclose(result.slack, [1.0 + result.u[0], 1.0 - result.u[0]], atol=1e-12)


def test_a_run_with_badly_scaled_infeasible_rows_completes_and_counts_them() -> None:
    """||a|| ~ 1e5 (unnormalised half-planes) and too little authority (+-2 N): before the rows were scaled,
    PIQP failed on the relaxed QP and the run stopped with NoSolutionFound; now it completes, and every
    infeasible step is counted, with the slack of its rows recorded."""
    from iclsafe import mjcf
    from iclsafe.barriers import BarrierSet, HalfPlane, Linear, SitePosition
    from iclsafe.control import ComputedTorque, EllipticSpiral
    from iclsafe.scenarios import POINT_MASS_MODEL, EstimatorSettings, ModelSpec, mujoco_scenario

    model = mjcf.load_model(POINT_MASS_MODEL.read_text().replace('ctrlrange="-20 20"', 'ctrlrange="-2 2"'), is_xml=True)
    scale = 1e5
    walls = BarrierSet(
        [HalfPlane([scale, 0.0], 0.5 * scale, name="right", normalize=False),
         HalfPlane([-scale, 0.0], 0.5 * scale, name="left", normalize=False)],
        SitePosition("center", "xy"), gamma=Linear(20.0), lift_gain=20.0,
    )
    reference = EllipticSpiral(radii=(2.0, 0.2), omega=2.0, growth=1.0, max_scale=1.0)
    scenario = mujoco_scenario(
        "badly_scaled", ModelSpec(model, ["x", "y"], initial_q=[0.0, 0.0]), [walls], ComputedTorque(reference, kp=100.0, kd=20.0), BOX,
        mode="robust", estimator=EstimatorSettings(gain=10.0),
    )
    result = scenario.run(2.2)  # the walls bind from step 2034 on: ~166 infeasible steps (3 s gave 966, at ~55 ms each)
    trace, summary = result.trace, result.summary
    assert summary.steps == 2200
    assert summary.infeasible_steps > 100
    assert summary.infeasible_steps == int(trace.infeasible[: trace.steps].sum())
    infeasible = trace.infeasible[: trace.steps]
    assert np.all(trace.slack[: trace.steps][infeasible].max(axis=1) > 0.0)
    assert np.all(np.abs(trace.u[: trace.steps]) <= 2.0)


def test_the_campaign_episodes_that_needed_trust_region_special_cases_run_clean() -> None:
    """Found by the first campaigns (seed 0 of 200), when the rows held over a trust region of inputs:
    with unbounded inputs the region's curvature allowance outran the room it gave (paper episodes 4
    and 0), a first step needed more expansions (paper episode 20) and the growth stepped over the
    sizes that work (arm episode 5). The rows built at each answer and checked there need none of it:
    every one of these episodes runs without an infeasible step."""
    from iclsafe.campaign.registry import resolve
    from iclsafe.campaign.settings import CampaignSettings
    from iclsafe.campaign.worker import draw_episode

    cases = [("paper_example", 4, "icl", 28.5), ("paper_example", 0, "robust", 10.5),
             ("paper_example", 20, "icl", 0.1), ("paper_example", 20, "robust", 30.0), ("two_link_arm", 5, "icl", 0.1)]
    for scenario_name, episode, mode, duration in cases:
        settings = CampaignSettings(scenario_name, 200, 0, duration=30.0)
        scenario = resolve(scenario_name).build(draw_episode(settings, episode), mode)
        summary = scenario.run(duration).summary
        assert summary.status == "completed", (scenario_name, episode, mode, summary.stop_reason)
        assert summary.infeasible_steps == 0 and summary.barrier_violation_steps == 0, (scenario_name, episode, mode)


def test_an_infeasible_step_keeps_an_unlimited_input_near_the_nominal() -> None:
    """Rows no input meets (u1 <= -1e9 and u1 >= 0) and no actuator limits: the relaxed QP alone would apply
    u1 ~ -5e8 (measured below with the cap lifted); the filter keeps it within relax_radius (1 + ||u_nom||)."""
    a = [[1.0, 0.0], [-1.0, 0.0]]
    u_nom = np.array([0.5, 0.2])
    free = SafetyFilter(BOX, [-np.inf] * 2, [np.inf] * 2, mode="robust", tuning=FilterTuning(relax_radius=1e12))
    wild = free(rows(a, c=[1e9, 0.0]), u_nom, BOX.center, 1.0)
    assert wild.infeasible and wild.u[0] < -1e8
    filt = SafetyFilter(BOX, [-np.inf] * 2, [np.inf] * 2, mode="robust")
    result = filt(rows(a, c=[1e9, 0.0]), u_nom, BOX.center, 1.0)
    assert result.infeasible and result.status == "relaxed"
    radius = filt.relax_radius * (1.0 + np.abs(u_nom).max())
    assert np.all(np.abs(result.u - u_nom) <= radius * (1 + 1e-12)) and result.u[0] == pytest.approx(u_nom[0] - radius)
    np.testing.assert_allclose(result.slack, [1e9 + result.u[0], -result.u[0]], rtol=1e-12)
    with pytest.raises(ConfigurationError, match="relax_radius must be positive and finite, got -1"):
        SafetyFilter(BOX, [-1.0], [1.0], tuning=FilterTuning(relax_radius=-1))


def test_a_row_that_misses_again_asks_its_whole_miss_more() -> None:
    """The backoff after a miss (safety_filter._grown): a first miss is taken for curvature in u and grows the
    backoff by the miss times (3 max miss / move)^2; a row that misses again asks its whole miss more (its model is
    wrong to first order: a kink of the bound); a row that holds keeps its backoff."""
    from iclsafe.filter.safety_filter import _grown

    backoff = np.full(2, 1e-6)
    scaled, predicted = np.array([6.9e-4, -1.0]), np.array([-7.4e-5, -0.5])
    first, missed = _grown(backoff, scaled, predicted, 0.05, np.zeros(2, dtype=bool))
    miss = 6.9e-4 + 7.4e-5
    assert first[0] == pytest.approx(max(1e-6, miss * (3 * 6.9e-4 / 0.05) ** 2), rel=1e-12)
    assert missed.tolist() == [True, False] and first[1] == 1e-6
    second, missed = _grown(first, scaled, predicted, 0.05, missed)
    assert second[0] == pytest.approx(miss, rel=1e-12) and second[1] == 1e-6
    assert missed.tolist() == [True, False]


def test_the_seven_joint_arm_step_that_oscillated_between_two_linearisations_is_solved() -> None:
    """Found by the 7-joint arm campaign (seed 0 of 50, episode 8, icl, t = 0.484 s): the sphere row's transported
    bound has a kink between two answers, so each answer's linear model sent the next solve to the other side and
    every one of the five builds missed by ~7e-4 (scaled), an infeasible step where MuJoCo's step has room. With a
    repeated miss asking its whole miss more, the step is solved and the episode has no infeasible step."""
    from iclsafe.campaign.registry import resolve
    from iclsafe.campaign.settings import CampaignSettings
    from iclsafe.campaign.worker import draw_episode

    settings = CampaignSettings("panda", 50, 0, modes=("icl", "oracle"), duration=30.0)
    summary = resolve("panda").build(draw_episode(settings, 8), "icl").run(0.6).summary
    assert summary.status == "completed", summary.stop_reason
    assert summary.infeasible_steps == 0 and summary.barrier_violation_steps == 0
    assert summary.max_barrier < 0.0


@pytest.mark.parametrize(("name", "mode", "duration"), [("point_mass", "icl", 2.0), ("point_mass", "robust", 2.0), ("panda", "icl", 0.6)])
def test_the_compiled_step_is_the_python_loop_bitwise(name: str, mode: str, duration: float, monkeypatch: pytest.MonkeyPatch) -> None:
    """The filter step through compiled passes (filter/_step_kernel.py: one call from the context on, on the point
    mass, whose rows are affine, and on the 7-joint arm's chains, MuJoCo's kinematics called from it) and as the Python
    loop, on the same inputs at every step of a run: the same input, rows, bound, status and counts, bit for bit."""
    from iclsafe.scenarios import panda

    scenario = point_mass(mode=mode) if name == "point_mass" else panda(mode=mode)
    scenario.loop.safety_filter.restore = False  # with step 4 an unverified compiled step is redone in Python anyway
    scenario.loop.chunked = False  # (the filter's own step is what is compared: the per-step path calls it)
    steps = round(duration / scenario.loop.dynamics.dt)
    step = SafetyFilter._step
    compiled_paths = {name: getattr(SafetyFilter, name) for name in ("_whole_step", "_fused_step")}
    seen = {"steps": 0, "active": 0, "compiled": 0, "solves": 0}

    def both(self, builder, u_nom, theta_hat, theta_ub, transported):  # type: ignore[no-untyped-def]
        used: list[object] = []
        for name, path in compiled_paths.items():
            monkeypatch.setattr(SafetyFilter, name, lambda *a, path=path: used.append(path(*a)) or used[-1])
        compiled = step(self, builder, u_nom, theta_hat, theta_ub, transported)
        for name in compiled_paths:
            monkeypatch.setattr(SafetyFilter, name, lambda *a: None)
        plain = step(self, builder, u_nom, theta_hat, theta_ub, transported)
        assert np.array_equal(compiled.u, plain.u)
        assert np.array_equal(compiled.theta_con, plain.theta_con)
        assert np.array_equal(compiled.rows.a, plain.rows.a) and np.array_equal(compiled.rows.c, plain.rows.c)
        assert (compiled.status, compiled.linearisations, compiled.solves, compiled.active, compiled.infeasible) == (
            plain.status, plain.linearisations, plain.solves, plain.active, plain.infeasible)
        seen["steps"] += 1
        seen["active"] += int(plain.active)
        seen["compiled"] += int(any(result is not None for result in used))
        seen["solves"] += plain.solves
        return compiled

    monkeypatch.setattr(SafetyFilter, "_step", both)
    outcome = scenario.loop.run(duration)
    assert outcome.status == "completed" and seen["steps"] == steps
    assert seen["compiled"] == steps  # every step took the compiled path
    assert seen["active"] > 0.15 * steps and seen["solves"] > 0.15 * steps  # and the filter worked on many of them


class _KinkedStep(StepRows):
    """Rows ``f_i(u) = g_i^T u + k_i |h_i^T u - d_i| + c_i``: convex in ``u`` with a kink, as a parameter bound's
    support function makes the rows of a step; exact at the input they are built for, tangent elsewhere."""

    def __init__(self, g: np.ndarray, k: np.ndarray, h: np.ndarray, d: np.ndarray, c: np.ndarray) -> None:
        self.g, self.k, self.h_dir, self.d, self.c0 = g, k, h, d, c
        n = g.shape[0]
        self.h, self.psi, self.target = np.zeros(n), np.zeros(n), np.zeros(n)

    def value(self, u: np.ndarray) -> np.ndarray:
        return self.g @ u + self.k * np.abs(self.h_dir @ u - self.d) + self.c0

    def at(self, u: np.ndarray) -> ConstraintRows:
        a = self.g + (self.k * np.sign(self.h_dir @ u - self.d))[:, None] * self.h_dir
        n = a.shape[0]
        return ConstraintRows(a=a, phi=np.zeros((n, 3)), c=self.value(u) - a @ u, h=self.h, psi=self.psi, y=np.zeros(1),
                              target=self.target, remainder=np.zeros(n), u_lin=np.array(u, dtype=float))


class _Fixed(RowBuilder):
    def __init__(self, step: _KinkedStep) -> None:
        self.step, self.names = step, tuple(f"row{i}" for i in range(step.g.shape[0]))

    def prepare(self, context: BoundContext) -> StepRows:
        return self.step


def _kinked(rng: np.random.Generator) -> _KinkedStep:
    return _KinkedStep(rng.normal(size=(3, 2)), rng.uniform(0.5, 3.0, 3), rng.normal(size=(3, 2)), rng.normal(size=3), rng.normal(size=3))


def test_an_input_inside_the_rows_model_is_applied_where_every_linearisation_misses() -> None:
    """Three kinked rows (seed 0, draw 4) the nominal violates: each QP answer of steps 1-3 crosses a kink and
    misses, so five builds end unverified; the search of step 4 (the deepest point of the tangents built, near the
    best answer) finds an input every row accepts, and the rows built there say so."""
    rng = np.random.default_rng(0)
    for _ in range(4):
        step, u_nom = _kinked(rng), rng.normal(size=2) * 3.0
    plain = SafetyFilter(BOX, [-10.0, -10.0], [10.0, 10.0], mode="robust", tuning=FilterTuning(restore=False))(_Fixed(step), u_nom, BOX.center, 1.0)
    assert plain.infeasible and plain.status == "unverified" and step.value(plain.u).max() > 0.0
    found = SafetyFilter(BOX, [-10.0, -10.0], [10.0, 10.0], mode="robust")(_Fixed(step), u_nom, BOX.center, 1.0)
    assert not found.infeasible and found.status == "restored" and found.linearisations > plain.linearisations
    assert step.value(found.u).max() <= 0.0 and np.all(found.rows.a @ found.u + found.rows.c <= 0.0)
    assert np.all(found.slack == 0.0)


def test_on_random_kinked_rows_the_search_leaves_no_step_infeasible_that_has_room() -> None:
    """200 draws of three kinked rows on [-10, 10]^2; on those where a 201 x 201 grid finds room, steps 1-3 alone
    call 9 of 48 infeasible and the search leaves none (measured); every input applied as feasible meets every row."""
    rng = np.random.default_rng(0)
    axis = np.linspace(-10.0, 10.0, 201)
    grid = np.stack(np.meshgrid(axis, axis), -1).reshape(-1, 2)
    counts, room = {False: 0, True: 0}, 0
    for _ in range(200):
        step = _kinked(rng)
        if (grid @ step.g.T + step.k * np.abs(grid @ step.h_dir.T - step.d) + step.c0).max(axis=1).min() > -1e-3:
            continue
        room += 1
        u_nom = rng.normal(size=2) * 3.0
        for restore in (False, True):
            result = SafetyFilter(BOX, [-10.0, -10.0], [10.0, 10.0], mode="robust", tuning=FilterTuning(restore=restore))(_Fixed(step), u_nom, BOX.center, 1.0)
            counts[restore] += result.infeasible
            if not result.infeasible:
                assert step.value(result.u).max() <= 0.0
    assert room == 48
    assert counts[False] >= 6 and counts[True] == 0


# a state of the payload scenario's robust run (7.248 s, gains 10, the nominal's error clipped at 0.2 rad) where the
# rows' model moves strongly with u (the whole ten-parameter box: remainders and parameter bounds of the size of the
# rows' reach) and neither the linearisations nor the trust-region search of step 4 find an input
PAYLOAD_STATE = dict(
    q=[2.775914, 1.015759, 2.728015, -1.232954, 2.634246, 2.867067, 1.522191],
    v=[-0.079709, -0.74064, 0.183276, -0.126007, -0.235446, -0.448877, -0.966352],
    u_nom=[6.458799, -23.64464, 21.174089, 1.444713, -0.171548, -5.107351, 2.033576],
)


@pytest.mark.xdist_group("payload")  # (one worker compiles the payload arm's kernels: README, the test command)
def test_cutting_planes_find_an_input_where_the_trust_region_does_not(monkeypatch: pytest.MonkeyPatch) -> None:
    """Step 4's second search at a recorded state of the 7-joint arm with an unknown payload (robust, the whole box):
    without it (and without step 5) the step is infeasible; with it the filter applies an input the rows built there
    accept, and MuJoCo's own step meets every barrier's target there for the true payload and for the 128 corner
    payloads of the box. Without it but with step 5, the box rows over the consistent payloads find an input that MuJoCo's
    step also keeps for all 129."""
    import copy

    import mujoco

    import iclsafe.filter.safety_filter as module
    from iclsafe import mjcf
    from iclsafe.scenarios.payload import PayloadRandomizer
    from iclsafe.dynamics import set_body_parameters
    from iclsafe.feasibility import FeasibilityOracle
    from iclsafe.scenarios import PayloadConfig, payload
    from iclsafe.scenarios.panda import barrier_sets

    from models import panda_with_motors

    config = PayloadConfig(error_limit=0.2, guarded_bodies=(), column_radius=None)  # (the arm and barriers the state was recorded with)
    scenario = payload(panda_with_motors(), mode="robust", config=config)
    loop = scenario.loop
    q, v, u_nom = (np.array(PAYLOAD_STATE[k]) for k in ("q", "v", "u_nom"))

    def filtered() -> object:
        loop.safety_filter.reset()
        loop.dynamics.update(q, v, 7.248)
        return loop.safety_filter(loop.row_builder, u_nom, loop.estimator.theta_hat, loop.estimator.theta_ub)

    def no_box_rows(context: object, level: int = 0) -> None:
        return None

    monkeypatch.setattr(loop.row_builder, "box_rows", no_box_rows)  # (step 4 alone: no step 5)
    monkeypatch.setattr(module, "CUTTING_PLANES", 0)
    alone = filtered()
    monkeypatch.undo()
    monkeypatch.setattr(loop.row_builder, "box_rows", no_box_rows)
    found = filtered()
    monkeypatch.undo()
    monkeypatch.setattr(module, "CUTTING_PLANES", 0)
    boxed = filtered()  # no cutting planes, but step 5's box rows over the consistent payloads
    monkeypatch.undo()
    assert alone.infeasible and alone.status == "unverified"
    assert not boxed.infeasible
    assert not found.infeasible and found.status == "restored" and np.all(found.slack == 0.0)
    models = [loop.plant.model]
    arm = panda_with_motors()
    for theta in PayloadRandomizer(config).corners():  # every corner of mass x centre of mass x dampings
        corner = copy.deepcopy(arm)
        set_body_parameters(corner, config.body, theta[:10])
        corner.dof_damping[mjcf.uncertain_dofs(corner, config.uncertain_joints)] = theta[10:]
        mujoco.mj_setConst(corner, mujoco.MjData(corner))
        models.append(corner)
    oracle = FeasibilityOracle(models, barrier_sets(models[0], config), loop.safety_filter.u_lower, loop.safety_filter.u_upper)
    h, _, target = oracle.targets(q, v)
    margins = oracle.margins(q, v, found.u, target, h)
    boxed_margins = oracle.margins(q, v, boxed.u, target, h)
    print(f"{alone.status} -> {found.status} after {found.linearisations} builds; least MuJoCo margin over 129 payloads {margins.min():.3e}; "
          f"the box rows' input {boxed_margins.min():.3e}")
    assert boxed_margins.min() >= 0.0  # (the box rows hold for every consistent payload, these corners among them)
    assert margins.shape == (129, 16) and margins.min() >= 0.0


def test_the_guard_refuses_rows_that_do_not_say_where_their_barrier_is_crossed() -> None:
    """guard_changes needs the lifted rows' crossing (-H/dt); rows without it get a one-line error naming their type."""
    step = _kinked(np.random.default_rng(0))
    guarded = SafetyFilter(BOX, [-10.0, -10.0], [10.0, 10.0], mode="icl", guard_changes=True)
    with pytest.raises(ConfigurationError, match="guard_changes needs rows that say where their barrier is crossed .*_KinkedStep does not"):
        guarded(_Fixed(step), np.zeros(2), BOX.center, 1.0)


def test_tuning_is_the_filters_knobs_as_they_are_now() -> None:
    """``SafetyFilter.tuning`` is read from the live attributes (what the start check copies a filter with), so a knob
    changed after the filter was made is carried over, and it is checked like a new one."""
    filt = SafetyFilter(BOX, [-1.0], [1.0], mode="robust", tuning=FilterTuning(linearisations=3, relax_radius=2.0))
    assert (filt.linearisations, filt.relax_radius, filt.restore) == (3, 2.0, True)
    filt.restore = False
    tuning = filt.tuning
    assert (tuning.linearisations, tuning.relax_radius, tuning.restore, tuning.compiled) == (3, 2.0, False, filt.compiled)
    filt.linearisations = 0
    with pytest.raises(ConfigurationError, match="linearisations must be a whole number >= 1, got 0"):
        _ = filt.tuning


def test_the_cutting_plane_search_ends_when_no_input_is_inside_the_models_at_all(monkeypatch: pytest.MonkeyPatch) -> None:
    """Models with no input inside (``u_0 <= -1`` and ``u_0 >= 1``): after the first program at depth ``e`` finds
    nothing, one at depth 0 finds nothing either, and the search ends there (2 programs, not :data:`CUTTING_PLANES`).
    Models with inputs only near their boundary (``0 <= u_0 <= 1e-3``): the programs at depths ``e, e/4, ...`` until
    one is thin enough (``4^-6 e``, the 7th), plus the one at depth 0, and the input the 7th found."""
    import iclsafe.filter.safety_filter as module

    filt = point_mass(mode="robust").loop.safety_filter
    depths: list[float] = []
    nearest = module.nearest_inside

    def counted(G, b, lb, ub, start, scale=None):  # type: ignore[no-untyped-def]
        depths.append(float(b[0] - bounds[0]))
        return nearest(G, b, lb, ub, start, scale)

    monkeypatch.setattr(module, "nearest_inside", counted)
    checked: list[np.ndarray] = []

    def check(u):  # type: ignore[no-untyped-def]
        checked.append(u)
        return (0.0, u, None, None), None

    G = np.array([[1.0, 0.0], [-1.0, 0.0]])
    start = np.zeros(2)
    bounds = np.array([-1.0, -1.0])
    assert filt._cutting_planes(check, G, bounds, start, 1.0) is None
    assert depths == [-1.0, 0.0] and checked == []
    depths.clear()
    bounds = np.array([1e-3, 0.0])
    found = filt._cutting_planes(check, G, bounds, start, 1.0)
    assert depths == [-1.0, 0.0] + [-(0.25 ** k) for k in range(1, 7)]
    assert found is not None and len(checked) == 1 and 4.0 ** -6 - 1e-12 <= checked[0][0] <= 1e-3 - 4.0 ** -6 + 1e-12


@pytest.mark.parametrize("mode", ["robust", "icl"])
def test_an_input_its_rows_accept_is_verified_before_any_qp_is_built(mode: str) -> None:
    """The compiled pass checks the rows at their input first (filter._kernels.exact_check) and builds the QP
    (model_rows: the bound's slope in u, the scaled rows) only when some row misses there. Split or fused, the
    numbers are the same to the bit, and the early test is the loop's ``max(excess / scale) <= 0``, also on rows
    with no reach and rows of huge norm."""
    from iclsafe.filter import _kernels as K
    from iclsafe.filter import _step_kernel as S

    filt = SafetyFilter(BOX, [-5.0] * 2, [5.0] * 2, mode=mode)
    args = filt._bound_args(np.array([2.1, 0.9, 1.1]), 0.3, None)
    rng = np.random.default_rng(17)
    lb, ub = np.full(2, -5.0), np.full(2, 5.0)
    accepted = missed = 0
    for k in range(200):
        d = 4
        a = rng.normal(size=(d, 2)) * np.where(rng.uniform(size=(d, 1)) < 0.2, 0.0, 10.0 ** rng.uniform(-3, 300, (d, 1)))
        phi, phi_u, c_u = rng.normal(size=(d, 3)), 0.1 * rng.normal(size=(d, 3, 2)), 0.1 * rng.normal(size=(d, 2))
        u = rng.uniform(-1.0, 1.0, 2)
        c = -(a @ u) - rng.uniform(-0.5, 4.0, d)  # some rows hold at u, some miss
        fused = K.linearised_problem(args, a, phi, c, phi_u, c_u, u, u, lb, ub)
        theta_con, excess = K.exact_check(args, a, phi, c, u)
        split = K.model_rows(args, (a, phi, c, phi_u, c_u), u, u, lb, ub, theta_con, excess)
        for x, y in zip(fused, split):
            np.testing.assert_array_equal(x, y)
        holds = bool(S._holds(theta_con, excess))
        assert holds == bool(np.max(fused.excess / fused.scale) <= 0.0), (k, fused.excess, fused.scale)
        accepted, missed = accepted + holds, missed + (not holds)
        if holds:
            rows = S.RowArrays(a, phi, c, np.zeros(d), np.zeros(d), phi_u, c_u)
            aim = S.Aim(u, np.ones(2), lb, ub, 50)
            code, problem, worst, u_next = S.attempt(rows, u, args, aim, np.zeros(d), np.zeros(d, dtype=np.bool_), S.no_model(), u, True, False)
            assert code == S.VERIFIED and worst <= 0.0 and u_next is u and problem.G.shape == (d, 0)
            np.testing.assert_array_equal(problem.theta_con, fused.theta_con)
            np.testing.assert_array_equal(problem.excess, fused.excess)
    assert accepted >= 20 and missed >= 20, (accepted, missed)
