"""The discrete-step rows against the true one-step change of each barrier, on random states.

For random states, parameters, inputs and contexts (the parameters the rows are told to hold
for), the rows are built at an input, the true MuJoCo model is stepped once with it and, for
every barrier row ``i``:

1. ``s (psi_i' - target_i) <= R_i`` with ``R_i = a_i^T u + phi_i^T theta + c_i`` the row's value
   at the true parameters (``s`` the true mass): a row that holds keeps ``psi_i`` under its
   target; for known parameters ``R_i`` *is* ``s (psi_i' - target_i)``, to round-off;
2. whenever ``h_i <= 0``, ``psi_i <= 0`` and ``psi_i' <= target_i``: ``h_i' <= 0`` (the barrier
   stays safe over the step, the induction of the row builders' docstrings).

Both damping treatments (MuJoCo's implicit ``eulerdamp`` and explicit), steps of 1, 5 and
20 ms; models with linear coordinates (point mass), a kinematic chain (two-link arm),
armature, tendons, springs and known damping (the light arm), and the two-link arm as arms ship
(implicitfast, force-limited position and general servos).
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


def _servo_arm() -> tuple[str, list[str], Box, object]:
    """The two-link arm as arms ship: implicitfast, a position servo and an affine general servo, both force-limited
    (the inputs are their targets, inside each state's unclipped box)."""
    xml = TWO_LINK.replace('integrator="Euler"', 'integrator="implicitfast"')
    xml = xml.replace('<motor joint="shoulder" ctrlrange="-40 40"/>',
                      '<position joint="shoulder" kp="80" kv="4" ctrlrange="-3 3" forcerange="-40 40"/>')
    xml = xml.replace('<motor joint="elbow" ctrlrange="-25 25"/>',
                      '<general joint="elbow" gainprm="50" biastype="affine" biasprm="0 -50 -2" ctrlrange="-3 3" forcerange="-25 25"/>')
    _, joints, box, sets = _two_link()
    return xml, joints, box, sets


CASES = {"point_mass": _point_mass, "two_link": _two_link, "light_arm": _light_arm, "servo_arm": _servo_arm}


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


def _context(filt: SafetyFilter, rng: np.random.Generator, theta: np.ndarray) -> BoundContext:
    """A context of the filter's mode that allows the true theta (an estimate within a random certificate of it)."""
    ub = float(rng.uniform(0.0, 1.0) * filt.parameter_set.diameter)
    direction = rng.normal(size=theta.size)
    theta_hat = theta + ub * rng.uniform(0.0, 1.0) * direction / np.linalg.norm(direction)
    return filt.context(theta_hat, ub)


def _step_psi(builder, dynamics, context: BoundContext, q1: np.ndarray, v1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    """``(h, psi)`` at the state after the step (psi is the discrete lifting, see the row builders)."""
    dynamics.update(q1, v1, 0.0)
    after = builder.prepare(context)
    return after.h, after.psi


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    case=st.sampled_from(sorted(CASES)),
    dt=st.sampled_from([0.001, 0.005, 0.02]),
    implicit=st.booleans(),
    mode=st.sampled_from(["robust", "icl", "oracle"]),
    seed=st.integers(0, 2**31 - 1),
)
def test_rows_bound_the_true_one_step_change(case: str, dt: float, implicit: bool, mode: str, seed: int) -> None:
    """At the input they are built for, the rows bound MuJoCo's true step for every theta they allow:
    ``s (psi' - target) <= R`` with ``R = a^T u + phi^T theta + c`` at the true theta, and ``psi' <= target``
    keeps ``h' <= 0``; for known parameters the bound is the step itself (equality to round-off)."""
    xml, joints, box, make_sets = CASES[case]()
    rng = np.random.default_rng(seed)
    model = _model(xml, dt, implicit)
    dynamics = EulerLagrangeDynamics(model, joints)
    sets = make_sets(model)  # type: ignore[operator]
    builder = dynamics.bind(sets)
    theta = rng.uniform(box.lower, box.upper)
    filt = SafetyFilter(box, dynamics.u_lower, dynamics.u_upper, mode=mode, theta_true=theta)
    plant = MujocoPlant(_with_truth(model, joints, theta), joints)
    lo, hi = dynamics.u_lower, dynamics.u_upper
    for _ in range(20):
        q = rng.uniform(-1.0, 1.0, model.nq)
        v = rng.uniform(-2.0, 2.0, model.nv) * rng.uniform(0.0, 1.0)
        context = _context(filt, rng, theta)
        dynamics.update(q, v, 0.0)
        u = rng.uniform(*(builder.input_box() or (lo, hi)))  # (a force-limited servo's box moves with the state)
        rows = builder.rows(context, u)
        plant.reset(q, v)
        plant.step(u)
        h1, psi1 = _step_psi(builder, dynamics, context, *plant.state())
        R = rows.a @ u + rows.phi @ theta + rows.c
        gap = theta[0] * (psi1 - rows.target)
        tol = 1e-9 * (1.0 + np.abs(theta[0] * psi1) + np.abs(theta[0] * rows.target) + np.abs(R))
        assert np.all(gap <= R + tol), (gap, R)
        if mode == "oracle":
            np.testing.assert_allclose(gap, R, rtol=0, atol=1e-9 * float(np.max(tol / 1e-9)))
            np.testing.assert_allclose(rows.psi_next, psi1, rtol=1e-9, atol=1e-9)
            np.testing.assert_array_equal(rows.remainder, 0.0)
        # the induction: psi' <= target keeps h' <= 0
        held = (rows.h <= 0.0) & (rows.psi <= 0.0) & (psi1 <= rows.target)
        assert np.all(h1[held] <= 1e-12), h1[held]
    assert np.all(np.isfinite(rows.c))


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(case=st.sampled_from(sorted(CASES)), implicit=st.booleans(), seed=st.integers(0, 2**31 - 1))
def test_the_remainder_vanishes_quadratically_with_the_certificate(case: str, implicit: bool, seed: int) -> None:
    """icl's rows at an estimate within ``eps`` of the truth: the remainder (what the linearisation in
    theta leaves out) is O(eps^2), so icl tends to the oracle as the certificate shrinks."""
    xml, joints, box, make_sets = CASES[case]()
    rng = np.random.default_rng(seed)
    model = _model(xml, 0.005, implicit)
    dynamics = EulerLagrangeDynamics(model, joints)
    builder = dynamics.bind(make_sets(model))  # type: ignore[operator]
    theta = 0.5 * (box.lower + box.upper) + 0.2 * (box.upper - box.lower) * rng.uniform(-1, 1, box.dim)
    filt = SafetyFilter(box, dynamics.u_lower, dynamics.u_upper, mode="icl")
    q = rng.uniform(-1.0, 1.0, model.nq)
    v = rng.uniform(-2.0, 2.0, model.nv)
    u = rng.uniform(dynamics.u_lower, dynamics.u_upper)
    dynamics.update(q, v, 0.0)
    remainders = [builder.rows(filt.context(theta, eps), u).remainder for eps in (1e-2, 5e-3)]
    big = remainders[0] > 1e-14
    if big.any():
        ratio = remainders[1][big] / remainders[0][big]
        assert np.all(ratio <= 0.25 * 1.05 + 1e-6), ratio
    np.testing.assert_array_equal(builder.rows(filt.context(theta, 0.0), u).remainder, 0.0)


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


@settings(max_examples=20, deadline=None)
@given(case=st.sampled_from(["two_link", "light_arm"]), seed=st.integers(0, 2**31 - 1))
def test_the_global_reach_bounds_the_reach_at_every_configuration(case: str, seed: int) -> None:
    """A chain of hinges: the distance from the point to every hinge axis, at random configurations,
    never exceeds the bound computed once from the model (the compiled rows use it)."""
    xml, _, _, _ = CASES[case]()
    model = mjcf.load_model(xml, is_xml=True)
    coords = SitePosition("tip", "xz")
    coords.bind(model)
    assert coords.reach_bound is not None and coords.reach_bound > 0.0
    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    for _ in range(50):
        data.qpos[:] = rng.uniform(-np.pi, np.pi, model.nq)
        mujoco.mj_kinematics(model, data)
        assert coords.reach(data) <= coords.reach_bound * (1 + 1e-12)
