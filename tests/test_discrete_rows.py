"""The discrete-step rows against the true one-step change of each barrier, on random states.

For random states, parameters, inputs and contexts (the parameters and inputs the rows are
told to hold for), the true MuJoCo model is stepped once and, for every barrier row ``i``:

1. ``psi_i' - target_i <= h (1 + lambda_i h) R_i / s`` with ``R_i = a_i^T u + phi_i^T theta + c_i``
   the row's value at the true parameters: a row that holds (``R_i <= 0``) keeps ``psi_i`` under
   its target, and the bound is what the row claims about the step;
2. whenever ``h_i <= 0``, ``psi_i <= 0`` and ``psi_i' <= target_i``: ``h_i' <= 0`` (the barrier
   stays safe over the step, the induction of the row builders' docstrings).

Both damping treatments (MuJoCo's implicit ``eulerdamp`` and explicit), steps of 1, 5 and
20 ms; models with linear coordinates (point mass), a kinematic chain (two-link arm) and
armature, tendons, springs and known damping (the light arm).
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from models import TWO_LINK

from conftest import MODELS
from iclsafe import mjcf
from iclsafe.barriers import BarrierSet, HalfPlane, JointPositions, KeepOutDisk, Linear, Parabola, SitePosition, joint_limit_barriers
from iclsafe.dynamics import BoundContext, EulerLagrangeDynamics
from iclsafe.filter import Mode, SafetyFilter
from iclsafe.parameters import Box
from iclsafe.plants import MujocoPlant


def _point_mass() -> tuple[str, list[str], Box, object]:
    def sets(model: mujoco.MjModel) -> list[BarrierSet]:
        return [BarrierSet([Parabola(1.0), KeepOutDisk([0.3, 0.2], 0.1), HalfPlane([1.0, 1.0], 0.7)],
                           SitePosition("center", "xy"), gamma=Linear(3.0), lift_gain=2.5)]
    return (MODELS / "point_mass.xml").read_text(), ["x", "y"], Box([1.0, 0.0, 0.0], [3.0, 1.5, 1.5]), sets


def _two_link() -> tuple[str, list[str], Box, object]:
    def sets(model: mujoco.MjModel) -> list[BarrierSet]:
        return [
            BarrierSet([HalfPlane([0.0, -1.0], 0.6), KeepOutDisk([0.5, -0.4], 0.15)], SitePosition("tip", "xz"),
                       gamma=Linear(2.0), lift_gain=3.0),
            BarrierSet([HalfPlane([1.0], 2.5, name="elbow_max")], JointPositions(["elbow"]), gamma=Linear(1.5), lift_gain=1.0),
        ]
    return TWO_LINK, ["shoulder", "elbow"], Box([1.0, 0.0, 0.0], [3.0, 1.0, 1.0]), sets


def _light_arm() -> tuple[str, list[str], Box, object]:
    def sets(model: mujoco.MjModel) -> list[BarrierSet]:
        return [
            BarrierSet([HalfPlane([0.0, -1.0], 0.3, name="table")], SitePosition("tip", "xz"), gamma=Linear(4.0), lift_gain=4.0),
            joint_limit_barriers(model, ["shoulder", "elbow", "wrist"], margin=0.1, gamma=Linear(4.0), lift_gain=4.0),
        ]
    return (MODELS / "light_arm.xml").read_text(), ["shoulder", "elbow"], Box([0.2, 0.0, 0.0], [0.4, 0.25, 0.2]), sets


CASES = {"point_mass": _point_mass, "two_link": _two_link, "light_arm": _light_arm}


def _model(xml: str, dt: float, implicit: bool) -> mujoco.MjModel:
    model = mjcf.load_model(xml, is_xml=True)
    model.opt.timestep = dt
    if not implicit:
        model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
    return model


def _with_truth(model: mujoco.MjModel, joints: list[str], theta: np.ndarray) -> mujoco.MjModel:
    truth = copy.deepcopy(model)
    mujoco.mj_setTotalmass(truth, float(theta[0]))
    truth.dof_damping[mjcf.uncertain_dofs(truth, joints)] = theta[1:]
    mujoco.mj_setConst(truth, mujoco.MjData(truth))
    return truth


def _context(filt: SafetyFilter, rng: np.random.Generator, theta: np.ndarray, box: Box, lo: np.ndarray, hi: np.ndarray) -> BoundContext:
    """A context of the filter's mode that allows the true theta, with a random trust region."""
    ub = float(rng.uniform(0.0, 1.0) * box.diameter)
    direction = rng.normal(size=theta.size)
    theta_hat = theta + ub * rng.uniform(0.0, 1.0) * direction / np.linalg.norm(direction)
    u_ref = rng.uniform(lo, hi)
    rho = (hi - lo) * 10 ** rng.uniform(-3.0, 0.0)
    return filt.context(theta_hat, ub, np.maximum(lo, u_ref - rho), np.minimum(hi, u_ref + rho), u_ref)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    case=st.sampled_from(sorted(CASES)),
    dt=st.sampled_from([0.001, 0.005, 0.02]),
    implicit=st.booleans(),
    mode=st.sampled_from(["robust", "icl", "oracle"]),
    seed=st.integers(0, 2**31 - 1),
)
def test_rows_bound_the_true_one_step_change(case: str, dt: float, implicit: bool, mode: str, seed: int) -> None:
    xml, joints, box, make_sets = CASES[case]()
    rng = np.random.default_rng(seed)
    model = _model(xml, dt, implicit)
    dynamics = EulerLagrangeDynamics(model, joints)
    sets = make_sets(model)  # type: ignore[operator]
    builder = dynamics.bind(sets)
    lams = np.array([s.lift_gain for s in sets for _ in s.barriers])
    theta = rng.uniform(box.lower, box.upper)
    filt = SafetyFilter(box, dynamics.u_lower, dynamics.u_upper, mode=mode, theta_true=theta)
    plant = MujocoPlant(_with_truth(model, joints, theta), joints)
    lo, hi = dynamics.u_lower, dynamics.u_upper
    for _ in range(20):
        q = rng.uniform(-1.0, 1.0, model.nq)
        v = rng.uniform(-2.0, 2.0, model.nv) * rng.uniform(0.0, 1.0)
        context = _context(filt, rng, theta, box, lo, hi)
        u = rng.uniform(context.u_lower, context.u_upper)
        dynamics.update(q, v, 0.0)
        rows = builder.rows(context)
        plant.reset(q, v)
        plant.step(u)
        q1, v1 = plant.state()
        dynamics.update(q1, v1, 0.0)
        after = builder.rows(context)
        R = rows.a @ u + rows.phi @ theta + rows.c
        # 1. psi' - target <= h (1 + lambda h) R / s  (what the row claims about the step)
        claim = dt * (1.0 + lams * dt) * R / theta[0]
        scale = 1e-9 * (1.0 + np.abs(after.psi) + np.abs(rows.target) + np.abs(claim))
        assert np.all(after.psi - rows.target <= claim + scale), (after.psi - rows.target, claim)
        # 2. the induction: psi' <= target keeps h' <= 0
        held = (rows.h <= 0.0) & (rows.psi <= 0.0) & (after.psi <= rows.target)
        assert np.all(after.h[held] <= 1e-12), after.h[held]
    assert np.all(np.isfinite(rows.c))


def test_linear_rows_with_known_parameters_are_exact() -> None:
    """Joint limits, explicit damping, no armature, oracle: psi' - target = h (1 + lambda h) R / s exactly."""
    xml = TWO_LINK
    for dt in (0.001, 0.02):
        model = _model(xml, dt, implicit=False)
        dynamics = EulerLagrangeDynamics(model, ["shoulder", "elbow"])
        sets = [BarrierSet([HalfPlane([1.0, 0.0], 1.0), HalfPlane([0.0, -1.0], 2.0)], JointPositions(["shoulder", "elbow"]),
                           gamma=Linear(2.0), lift_gain=3.0)]
        builder = dynamics.bind(sets)
        theta = mjcf.true_parameters(model, ["shoulder", "elbow"])
        filt = SafetyFilter(Box([1.0, 0.0, 0.0], [3.0, 1.0, 1.0]), dynamics.u_lower, dynamics.u_upper, mode="oracle", theta_true=theta)
        plant = MujocoPlant(model, ["shoulder", "elbow"])
        rng = np.random.default_rng(1)
        for _ in range(20):
            q, v = rng.uniform(-1, 1, 2), rng.uniform(-2, 2, 2)
            u = rng.uniform(dynamics.u_lower, dynamics.u_upper)
            dynamics.update(q, v, 0.0)
            rows = builder.rows(filt.context(theta, 0.0, u, u, u))
            np.testing.assert_array_equal(rows.remainder, 0.0)
            plant.reset(q, v)
            plant.step(u)
            dynamics.update(*plant.state(), 0.0)
            after = builder.rows(filt.context(theta, 0.0, u, u, u))
            R = rows.a @ u + rows.phi @ theta + rows.c
            np.testing.assert_allclose(after.psi - rows.target, dt * (1 + 3.0 * dt) * R / theta[0], atol=1e-10)


def test_the_issue_case_light_damped_two_link_arm_at_20ms_stays_safe(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """The two-link arm at 1/20 of its mass, dampings 0.2 / 0.1 N m s/rad (heavy for its inertia), 20 ms.

    With the continuous-time rows the oracle filter left the safe set with every QP feasible
    (measured before this change: max h = +0.011 on 204 of 1500 steps, 0 infeasible).
    """
    from dataclasses import replace

    from iclsafe.scenarios import TwoLinkArmConfig, two_link_arm

    text = (MODELS / "two_link_arm.xml").read_text().replace('timestep="0.001"', 'timestep="0.02"')
    for before, after in (('mass="1.2"', 'mass="0.06"'), ('mass="0.6"', 'mass="0.03"'), ('mass="0.2"', 'mass="0.01"'),
                          ('ctrlrange="-40 40"', 'ctrlrange="-2 2"'), ('ctrlrange="-25 25"', 'ctrlrange="-1.25 1.25"'),
                          ('damping="0.2"', 'damping="0.1"'), ('damping="0.4"', 'damping="0.2"')):
        text = text.replace(before, after)
    path = tmp_path / "light_two_link.xml"
    path.write_text(text)
    config = replace(TwoLinkArmConfig(), theta_lower=(0.075, 0.0, 0.0), theta_upper=(0.15, 0.5, 0.5), window=0.2, sample_period=0.1)
    summary = two_link_arm(path, mode=Mode.ORACLE, config=config).run(30.0).summary
    assert summary.steps == 1500
    assert summary.barrier_violation_steps == 0 and summary.infeasible_steps == 0
    assert summary.max_barrier <= 0.0


def test_oracle_filter_on_the_light_arm_keeps_every_step_safe_at_20ms() -> None:
    """The failing case of the issue, on our light arm: implicit damping, 20 ms, curved and linear rows."""
    from iclsafe.scenarios import light_arm

    scenario = light_arm(mode=Mode.ORACLE)
    summary = scenario.run(6.0).summary
    assert summary.barrier_violation_steps == 0
    assert summary.max_barrier <= 0.0


@settings(max_examples=40, deadline=None)
@given(case=st.sampled_from(["two_link", "light_arm"]), seed=st.integers(0, 2**31 - 1), size=st.floats(1e-3, 1.0))
def test_kinematic_bounds_hold_along_the_step(case: str, seed: int, size: float) -> None:
    """||d^n y / d tau^n|| <= d_n on q + tau delta, tau in [0, 1], by finite differences of MuJoCo's site position."""
    xml, joints, _, _ = CASES[case]()
    model = mjcf.load_model(xml, is_xml=True)
    rng = np.random.default_rng(seed)
    coords = SitePosition("tip", "xz")
    coords.bind(model)
    data = mujoco.MjData(model)
    q0 = rng.uniform(-1.0, 1.0, model.nq)
    delta = rng.uniform(-1.0, 1.0, model.nv) * size
    data.qpos[:] = q0
    mujoco.mj_forward(model, data)
    d1, d2, d3 = coords.kinematic_bounds(model, data, np.abs(delta))
    s1, s2, _ = coords.kinematic_bounds(model, data, np.abs(delta), over_step=False)
    taus = np.linspace(0.0, 1.0, 401)
    ys = []
    for tau in taus:
        data.qpos[:] = q0 + tau * delta
        mujoco.mj_kinematics(model, data)
        ys.append(data.site_xpos[coords._site_id][[0, 2]].copy())
    y = np.array(ys)
    dtau = taus[1] - taus[0]
    y1 = np.gradient(y, dtau, axis=0)
    y2 = np.gradient(y1, dtau, axis=0)
    y3 = np.gradient(y2, dtau, axis=0)
    norms = [np.linalg.norm(v[3:-3], axis=1) for v in (y1, y2, y3)]
    noise = [1e-14 / dtau**n for n in (1, 2, 3)]  # round-off of the finite differences
    for norm, bound, tol in zip(norms, (d1, d2, d3), noise):
        assert norm.max() <= bound * (1 + 1e-3) + tol, (norm.max(), bound)
    assert norms[0][0] <= s1 * (1 + 1e-2) + noise[0] and norms[1][0] <= s2 * (1 + 1e-2) + noise[1]  # tau = 3 dtau: nearly the start
