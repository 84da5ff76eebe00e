"""The box feasibility oracle (iclsafe/box_feasibility.py) against checks made here with plain ``mujoco.mj_step``."""

from __future__ import annotations

from itertools import product

import mujoco
import numpy as np
import pytest

from iclsafe.barriers import BarrierSet, HalfPlane, Linear, SitePosition
from iclsafe.box_feasibility import BoxFeasibilityOracle
from iclsafe.scenarios.mujoco_truth import model_with_truth
from iclsafe.dynamics import body_parameters
from iclsafe.exceptions import ConfigurationError
from iclsafe.scenarios import TWO_LINK_ARM_MODEL, payload, two_link_arm
from iclsafe.scenarios.point_mass import DEFAULT_MODEL as POINT_MASS_MODEL

LOWER, UPPER = np.array([1.0, 0.0, 0.0]), np.array([3.0, 1.5, 1.5])  # the point mass's Theta: kg, N s/m, N s/m
WALL = 0.5  # h = x - 0.5 <= 0 [m]
GAIN = 2.0  # gamma and lambda [1/s]


def _wall() -> BarrierSet:
    return BarrierSet([HalfPlane.from_coefficients([1.0, 0.0], -WALL, name="wall")], SitePosition("center", "xy"), gamma=Linear(GAIN), lift_gain=GAIN)


def _by_hand(model: mujoco.MjModel, sets: list[BarrierSet], q: np.ndarray, v: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``T_i - psi_i'(u)`` for ``model``: the barriers' values around one plain ``mj_step`` (targets of the module doc)."""
    data = mujoco.MjData(model)
    for s in sets:
        s.coordinates.bind(model)  # type: ignore[union-attr]

    def values(qpos: np.ndarray) -> np.ndarray:
        data.qpos[:] = qpos
        mujoco.mj_kinematics(model, data)
        return np.array([float(b.value(s.coordinates.position(model, data))) + s.margin for s in sets for b in s.barriers])  # type: ignore[union-attr]

    dt = model.opt.timestep
    lift = np.array([s.lift_gain for s in sets for _ in s.barriers])
    h, h_prev = values(q), values(q - dt * v)
    psi = (h - h_prev) / dt + lift * h
    gamma = np.concatenate([np.asarray(s.gamma(psi[i : i + len(s)])) for i, s in zip(np.cumsum([0] + [len(s) for s in sets]), sets)])
    target = np.minimum(np.where(psi <= 0.0, np.minimum(psi - dt * gamma, 0.0), psi - dt * gamma), -h / dt)
    mujoco.mj_resetData(model, data)
    data.qpos[:], data.qvel[:], data.ctrl[:] = q, v, u
    mujoco.mj_step(model, data)
    h1 = values(data.qpos.copy())
    return target - ((h1 - h) / dt + lift * h1)


@pytest.mark.parametrize(("speed", "limit", "feasible"), [(1.0, 20.0, True), (2.5, 20.0, False), (1.0, 0.5, False)])
def test_the_point_mass_wall_has_the_answer_full_braking_gives_for_the_heaviest_vertex(speed: float, limit: float, feasible: bool) -> None:
    """Linear in ``u`` and one wall: the best input is full braking along x for every model at once, so the box is
    feasible iff each vertex's margin there (built here with ``model_with_truth``, stepped with ``mj_step``) is >= 0.
    At 2.5 m/s the truth (1.5 kg) can brake at +-20 N but the 3 kg vertices cannot: the box oracle says no."""
    q, v = np.array([0.45, 0.0]), np.array([speed, 0.0])
    u_lo, u_hi = np.full(2, -limit), np.full(2, limit)
    oracle = BoxFeasibilityOracle(POINT_MASS_MODEL, ("x", "y"), [_wall()], u_lo, u_hi, LOWER, UPPER, samples=3)
    found = oracle.check(q, v)
    brake = np.array([-limit, 0.0])
    by_vertex = {
        theta: float(_by_hand(model_with_truth(POINT_MASS_MODEL, ("x", "y"), theta), [_wall()], q, v, brake)[0])
        for theta in product(*zip(LOWER, UPPER))
    }
    best = min(by_vertex.values())
    assert (best >= 0.0) is feasible and found.feasible is feasible
    assert found.u[0] == pytest.approx(-limit, abs=1e-9)
    assert found.margin == pytest.approx(best, rel=1e-7, abs=1e-9)
    assert found.worst_theta[0] == 3.0 and found.worst_theta[1] == 0.0  # heaviest, least damped along x
    assert found.thetas.shape == (8 + 3 + 1, 3) and found.labels[-1] == "truth"
    if speed == 2.5:  # the truth alone has an input: the box, not the physics, runs out
        truth = oracle.check(q, v, oracle.truth, oracle.truth)
        assert truth.feasible and truth.labels == ("truth",)  # (the degenerate box: its vertex and samples are the truth)
        assert by_vertex[(1.0, 0.0, 0.0)] > 0.0


def test_an_input_it_returns_meets_every_target_for_every_vertex_when_restepped() -> None:
    """The two-link arm, robust, elbow moving towards its limit and a shoulder swing: the box oracle's input, applied
    to each vertex of Theta compiled here from the MJCF (and to its samples' parameters), meets every barrier's target
    under plain ``mj_step``, and the margins it reports are those."""
    scenario = two_link_arm(mode="robust")
    loop = scenario.loop
    oracle = BoxFeasibilityOracle.from_scenario(scenario, samples=2)
    q0 = loop.initial_state[0]
    q, v = q0 + np.array([0.3, 0.4]), np.array([-1.0, 1.5])
    found = oracle.check(q, v)
    assert found.feasible and found.margin >= 0.0
    joints = loop.plant.uncertain_joints
    lower, upper = loop.safety_filter.parameter_set.bounding_box()
    vertices = [np.array(t) for t in product(*zip(lower, upper))]
    assert len(vertices) == 8 and found.thetas.shape == (8 + 2 + 1, 3)
    for k, theta in enumerate(found.thetas):
        model = model_with_truth(TWO_LINK_ARM_MODEL, joints, theta)
        margins = _by_hand(model, list(loop.barrier_sets), q, v, found.u)
        assert margins.min() >= -1e-12
        np.testing.assert_allclose(found.margins[k], margins, rtol=1e-9, atol=1e-9)
    assert any(np.array_equal(theta, vertex) for theta in found.thetas for vertex in vertices[:1])
    assert all(any(np.array_equal(theta, vertex) for theta in found.thetas) for vertex in vertices)


def test_a_sub_box_narrows_the_models_and_a_box_outside_theta_is_refused() -> None:
    """``check(q, v, lower, upper)`` on a sub-box checks its vertices (icl's certificate box); one that leaves Theta, or a
    mis-shaped state, is one ConfigurationError."""
    oracle = BoxFeasibilityOracle(POINT_MASS_MODEL, ("x", "y"), [_wall()], np.full(2, -20.0), np.full(2, 20.0), LOWER, UPPER, samples=0)
    thetas, labels = oracle.parameters([1.2, 0.7, 0.3], [1.8, 0.7, 0.3])
    assert thetas.shape == (3, 3) and labels == ("vertex 0", "vertex 1", "truth")
    np.testing.assert_allclose(thetas[:2, 0], [1.2, 1.8])
    q, v = np.array([0.45, 0.0]), np.array([2.5, 0.0])  # Theta: infeasible (test above); light masses only: feasible
    assert oracle.check(q, v, [1.0, 0.0, 0.0], [1.8, 1.5, 1.5]).feasible
    with pytest.raises(ConfigurationError, match="not inside Theta"):
        oracle.check(q, v, [0.5, 0.0, 0.0], [1.8, 1.5, 1.5])
    with pytest.raises(ConfigurationError, match="state must be finite"):
        oracle.check(np.zeros(3), v)


@pytest.mark.xdist_group("payload")  # (one worker compiles the payload arm's kernels: README, the test command)
def test_the_payload_points_are_consistent_payloads_written_as_given() -> None:
    """The payload form: point masses at the 8 corners of the 10 cm centre box at 3 kg, the bare body at 0 kg, each
    times the 8 damping vertices, random consistent payloads, the truth; every one inside Theta, and the model a slot
    holds has exactly those ten parameters (MuJoCo's mass, ipos, iquat, inertia read back)."""
    scenario = payload(mode="robust")
    oracle = BoxFeasibilityOracle.from_scenario(scenario, samples=3)
    thetas, labels = oracle.parameters()
    assert thetas.shape == ((1 + 8) * 8 + 3 + 1, 13)
    lower, upper = scenario.loop.safety_filter.parameter_set.bounding_box()
    assert ((thetas >= lower - 1e-12) & (thetas <= upper + 1e-12)).all()
    own = oracle.payload.own  # type: ignore[union-attr]
    corners = thetas[[i for i, name in enumerate(labels) if name.startswith("payload 3 kg")]]
    assert len(corners) == 64 and np.allclose(corners[:, 0], own[0] + 3.0)
    np.testing.assert_allclose(np.sort(np.unique(np.round((corners[:, 1:4] - own[1:4]) / 3.0, 12), axis=0), axis=0)[[0, -1]], [[-0.05, -0.05, 0.08], [0.05, 0.05, 0.18]])
    models = oracle.models(thetas, labels)
    for k in (0, 9, 40, len(labels) - 2):
        np.testing.assert_allclose(body_parameters(models[k], "link7"), thetas[k, :10], rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(models[k].dof_damping[oracle._dofs], thetas[k, 10:])
    np.testing.assert_allclose(body_parameters(models[-1], "link7"), scenario.theta_true[:10], rtol=1e-12)
    found = oracle.check(*scenario.loop.initial_state)
    assert found.feasible and found.margins.shape == (len(labels), len(scenario.loop.barrier_names))
