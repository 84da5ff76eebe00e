"""The safety filter's QP metric (``input_weight``): the weighted QP against closed forms and a second solver, the
compiled step against the Python loop with a weight, ``mjcf.inertia_weight`` against MuJoCo's own forward dynamics,
and what it changes on the arm without armature (the wrist no longer spins up)."""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pytest
import qpsolvers

from iclsafe import ConfigurationError, mjcf
from iclsafe.dynamics import ConstraintRows
from iclsafe.filter import SafetyFilter
from iclsafe.parameters import Box
from iclsafe.scenarios import GEN3_MODEL, PandaConfig, gen3, panda
from iclsafe.scenarios.gen3 import Gen3Config, START

BOX = Box([1.0, 0.0, 0.0], [3.0, 1.5, 1.5])


def _rows(a: np.ndarray, c: np.ndarray) -> ConstraintRows:
    d = a.shape[0]
    return ConstraintRows(a=a, phi=np.zeros((d, 3)), c=c, h=np.zeros(d), psi=np.zeros(d), y=np.zeros(2), target=np.zeros(d),
                          remainder=np.zeros(d))


@pytest.mark.parametrize("solver", ["projection", "piqp"])
def test_one_row_weighted_qp_is_the_closed_form(solver: str) -> None:
    """min sum_j w_j (u_j - u_nom_j)^2 s.t. a^T u + c <= 0 is u_nom - max(0, a^T u_nom + c) W^-1 a / (a^T W^-1 a)."""
    rng = np.random.default_rng(5)
    for _ in range(100):
        w = np.exp(rng.uniform(-3.0, 6.0, size=3))
        filt = SafetyFilter(BOX, [-np.inf] * 3, [np.inf] * 3, mode="oracle", theta_true=[2.0, 1.0, 1.0], solver=solver, input_weight=w)
        a, u_nom, c = rng.normal(size=3), rng.normal(scale=3.0, size=3), rng.normal()
        result = filt(_rows(a[None, :], np.array([c])), u_nom, np.zeros(3), 0.0)
        expected = u_nom - max(0.0, a @ u_nom + c) / (a @ (a / w)) * (a / w)
        np.testing.assert_allclose(result.u, expected, rtol=1e-6, atol=1e-6 * (1.0 + np.abs(expected).max()))
        assert not result.infeasible


def test_weighted_qp_with_a_box_is_the_second_solvers_answer() -> None:
    """Several rows and an actuator box: the filter's QP is P = diag(w), q = -w u_nom on its scaled rows, and the
    compiled projection's answer of it is qpsolvers' PIQP answer; the input applied meets every row."""
    rng = np.random.default_rng(6)
    lb, ub = np.full(4, -2.0), np.full(4, 2.0)
    checked = 0
    for _ in range(200):
        w = np.exp(rng.uniform(-2.0, 5.0, size=4))
        filt = SafetyFilter(BOX, lb, ub, mode="oracle", theta_true=[2.0, 1.0, 1.0], input_weight=w)
        a, c, u_nom = rng.normal(size=(3, 4)), rng.normal(scale=0.5, size=3), rng.normal(scale=3.0, size=4)
        problem = filt.build(_rows(a, c), u_nom, np.zeros(3), 0.0)
        np.testing.assert_array_equal(problem.P, np.diag(w))
        np.testing.assert_array_equal(problem.q, -w * u_nom)
        result = filt.solve(problem)
        x = qpsolvers.solve_qp(problem.P, problem.q, problem.G, problem.b, lb=lb, ub=ub, solver="piqp", eps_abs=1e-11, eps_rel=1e-11)
        assert result.infeasible == (x is None)
        if x is None:
            continue
        # PIQP stops within its tolerance of the optimum (up to ~2e-5 away where w spans 1e3); the projection is exact:
        # as close, feasible, and never costlier
        np.testing.assert_allclose(result.u, x, atol=1e-4)
        cost = [0.5 * u @ problem.P @ u + problem.q @ u for u in (result.u, x)]
        assert cost[0] <= cost[1] + 1e-9 * (1.0 + abs(cost[1]))
        assert problem.violation(result.u) <= 1e-9 and float(np.max(a @ result.u + c)) <= 1e-9
        checked += 1
    assert checked > 100


def test_a_bad_input_weight_is_one_line_naming_it() -> None:
    for bad in ([1.0, 0.0], [1.0, np.nan], [1.0, 2.0, 3.0], [[1.0, 1.0]]):
        with pytest.raises(ConfigurationError, match=r"input_weight must be 2 finite positive numbers \(one per input\), got") as info:
            SafetyFilter(BOX, [-1.0, -1.0], [1.0, 1.0], input_weight=bad)
        assert "\n" not in str(info.value)
    for bad in ("inertia", [1.0, "a"], {"a": 1.0}):
        with pytest.raises(ConfigurationError, match=r"input_weight must be 2 finite positive numbers \(one per input\), got") as info:
            SafetyFilter(BOX, [-1.0, -1.0], [1.0, 1.0], input_weight=bad)
        assert "\n" not in str(info.value)
    with pytest.raises(ConfigurationError, match=r"input_weight 'acceleration' is not a known metric; valid: 'inertia'"):
        gen3(mode="oracle", config=replace(Gen3Config(), input_weight="acceleration"))
    filt = SafetyFilter(BOX, [-1.0, -1.0], [1.0, 1.0], input_weight=[1.0, 4.0])
    with pytest.raises(ValueError, match="read-only"):
        filt.input_weight[0] = 2.0  # (the QP's matrices are set up from it once)


def test_inertia_weight_is_the_acceleration_a_unit_input_gives_its_own_joint() -> None:
    """Against MuJoCo's forward dynamics: the change of ``qacc`` when actuator ``j``'s ctrl goes up by one, read along
    its own transmission (``B^T dqacc``), relative to the smallest; on the arm without armature the wrist's is hundreds
    of times the shoulder's."""
    m = mjcf.load_model(GEN3_MODEL)
    d = mujoco.MjData(m)
    d.qpos[:] = START
    mujoco.mj_forward(m, d)
    base = d.qacc.copy()
    B = mjcf.actuation_matrix(m)
    response = np.zeros(m.nu)
    for j in range(m.nu):
        d.ctrl[:] = 0.0
        d.ctrl[j] = 1.0
        mujoco.mj_forward(m, d)
        response[j] = B[:, j] @ (d.qacc - base)
    weight = mjcf.inertia_weight(m, START)
    np.testing.assert_allclose(weight, response / response.min(), rtol=1e-9)
    assert weight.min() == 1.0 and weight[6] > 300.0 * weight[1]
    with pytest.raises(ConfigurationError, match=r"qpos must be 7 finite numbers \(nq\), got \[0.0\]"):
        mjcf.inertia_weight(m, [0.0])


def test_the_scenario_s_inertia_weight_never_reads_the_truth() -> None:
    """mujoco_scenario(input_weight="inertia") takes the dynamics form's effective inertia at the centre of Theta: two
    Pandas (0.1 kg m^2 armature, so the truth's own weights depend on its mass) whose true masses differ by 20 % get
    the same weights, to round-off, while the truth's own mass matrix would give others."""
    from iclsafe.scenarios import PANDA_MODEL

    config = replace(PandaConfig(), input_weight="inertia")
    weights, own = [], []
    for factor in (1.0, 1.2):
        model = mjcf.load_model(PANDA_MODEL)
        model.body_mass[:] *= factor
        model.body_inertia[:] *= factor
        weights.append(panda(model, mode="icl", config=config).loop.safety_filter.input_weight)
        own.append(mjcf.inertia_weight(model, config.initial_q))
    np.testing.assert_allclose(weights[0], weights[1], rtol=1e-9)
    assert np.max(np.abs(own[0] / own[1] - 1.0)) > 1e-3


def test_the_compiled_step_with_a_weight_is_the_python_loop_bitwise(monkeypatch: pytest.MonkeyPatch) -> None:
    """The 7-joint arm with the inertia metric: every step through the compiled passes equals the Python loop's, bit for
    bit (the weight reaches the compiled solver as it reaches the Python one)."""
    scenario = panda(mode="icl", config=replace(PandaConfig(), input_weight="inertia"))
    filt = scenario.loop.safety_filter
    assert not np.all(filt.input_weight == 1.0)
    filt.restore = False
    scenario.loop.chunked = False  # (the filter's own step is what is compared: the per-step path calls it)
    step = SafetyFilter._step
    compiled_paths = {name: getattr(SafetyFilter, name) for name in ("_whole_step", "_fused_step")}
    seen = {"steps": 0, "solves": 0}

    def both(self, builder, u_nom, theta_hat, theta_ub, transported):  # type: ignore[no-untyped-def]
        for name, path in compiled_paths.items():
            monkeypatch.setattr(SafetyFilter, name, path)
        compiled = step(self, builder, u_nom, theta_hat, theta_ub, transported)
        for name in compiled_paths:
            monkeypatch.setattr(SafetyFilter, name, lambda *a: None)
        plain = step(self, builder, u_nom, theta_hat, theta_ub, transported)
        assert np.array_equal(compiled.u, plain.u) and (compiled.status, compiled.solves) == (plain.status, plain.solves)
        seen["steps"] += 1
        seen["solves"] += plain.solves
        return compiled

    monkeypatch.setattr(SafetyFilter, "_step", both)
    outcome = scenario.loop.run(0.6)
    assert outcome.status == "completed" and seen["steps"] == 300 and seen["solves"] > 30


def test_the_inertia_metric_keeps_the_wrist_of_the_arm_without_armature_slow() -> None:
    """gen3, icl, the first 12 s (the arm held at its barriers from about 3 s): with the least change in N m the filter
    meets its targets through the 6e-4 kg m^2 wrist, which spins past 20 rad/s; with the inertia metric (the scenario's
    default) no joint passes 12 rad/s, and every barrier holds in both (without the scenario's speed limit, which
    holds every joint below 1.5 rad/s whatever the metric)."""
    fastest = {}
    for weight in (None, "inertia"):
        result = gen3(mode="icl", config=replace(Gen3Config(), input_weight=weight, speed_limit=None)).run(12.0, keep_trace=True)
        assert result.summary.status == "completed" and result.summary.barrier_violation_steps == 0
        fastest[weight] = float(np.abs(np.asarray(result.trace.v)).max())
    assert fastest[None] > 20.0 and fastest["inertia"] < 12.0
