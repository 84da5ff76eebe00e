"""The rows over a parameter box from its damping vertices (iclsafe.dynamics.vertex_rows) against MuJoCo's true step.

For random states, inputs and boxes, the box rows ``W`` are built at an input; MuJoCo is stepped once with it for the
box's vertices and for random points inside the box (the claim is for every theta of the box, not only its vertices),
and for every barrier row ``psi'(theta) - target <= W / s_hi`` where ``W <= 0`` (``W / s_lo`` elsewhere): a box row
that holds keeps every barrier's lifting under its target for every theta of the box. The tightness check: on the
7-joint arm without armature the box rows leave a fifth of what the rows linearised at the box's centre leave above the
true worst case over the box.
"""

from __future__ import annotations

import itertools

import mujoco
import numpy as np
import pytest
from test_discrete_rows import CASES, _model, _with_truth

from iclsafe.dynamics import BoundContext, EulerLagrangeDynamics
from iclsafe.dynamics.euler_lagrange_rows import EulerLagrangeStepRows
from iclsafe.dynamics.vertex_rows import VertexStepRows, damping_vertices
from iclsafe.filter import SafetyFilter
from iclsafe.parameters import Box


def _true_lifting(builder, dynamics, model, joints, theta, q, v, u):  # type: ignore[no-untyped-def]
    """``psi'`` per barrier after MuJoCo's step from ``(q, v)`` under ``u`` with the true parameters ``theta``."""
    truth = _with_truth(model, joints, theta)
    data = mujoco.MjData(truth)
    data.qpos[:], data.qvel[:], data.ctrl[:] = q, v, u
    mujoco.mj_step(truth, data)
    assert data.nefc == 0  # (the Euler-Lagrange form: no constraint force in the step)
    dynamics.update(data.qpos.copy(), data.qvel.copy(), 0.0)
    psi1 = builder.prepare(BoundContext(theta, np.zeros_like(theta), 0.0, theta)).psi.copy()
    dynamics.update(q, v, 0.0)
    return psi1


def _box_context(box: Box, rng: np.random.Generator, whole: bool) -> BoundContext:
    """The whole box (robust) or a random sub-box of it (icl's certificate box)."""
    if whole:
        lower, upper = box.lower, box.upper
    else:
        a, b = rng.uniform(box.lower, box.upper), rng.uniform(box.lower, box.upper)
        lower, upper = np.minimum(a, b), np.maximum(a, b)
    ref, deviation = 0.5 * (lower + upper), 0.5 * (upper - lower)
    return BoundContext(ref, deviation, float(np.linalg.norm(deviation)), lower.copy())


def _check_case(model, joints, box, sets, rng, states, *, speed: float, thetas_inside: int = 6, refine: bool = False):  # type: ignore[no-untyped-def]
    dynamics = EulerLagrangeDynamics(model, joints)
    builder = dynamics.bind(sets)
    lo, hi = dynamics.u_lower, dynamics.u_upper
    checked = 0
    limited = model.jnt_limited.astype(bool)
    q_lo = np.where(limited, model.jnt_range[:, 0] + 0.1, -1.0)  # (inside the joint ranges: no constraint force)
    q_hi = np.where(limited, model.jnt_range[:, 1] - 0.1, 1.0)
    for k in range(states):
        q = rng.uniform(np.maximum(q_lo, -1.0), np.minimum(q_hi, 1.0))
        v = rng.uniform(-speed, speed, model.nv) * rng.uniform(0.0, 1.0)
        unit = rng.uniform(0.0, 1.0, lo.size)
        context = _box_context(box, rng, whole=k % 2 == 0)
        dynamics.update(q, v, 0.0)
        u_lo, u_hi = builder.input_box() or (lo, hi)  # (a force-limited servo's box moves with the state)
        u = u_lo + (u_hi - u_lo) * unit
        step = VertexStepRows(EulerLagrangeStepRows(builder, context), context, refine=True) if refine else builder.box_rows(context)
        assert step is not None
        rows = step.at(u)
        np.testing.assert_array_equal(rows.phi, 0.0)
        W = rows.a @ u + rows.c
        ref, dev = context.theta_ref, context.deviation
        s_lo, s_hi = ref[0] - dev[0], ref[0] + dev[0]
        corners = [np.array(t) for t in itertools.product(*zip(ref - dev, ref + dev))]
        inside = [rng.uniform(ref - dev, ref + dev) for _ in range(thetas_inside)]
        for theta in corners + inside:
            gap = _true_lifting(builder, dynamics, model, joints, theta, q, v, u) - rows.target
            claim = np.where(W <= 0.0, W / s_hi, W / s_lo)
            tol = 1e-9 * (1.0 + np.abs(gap) + np.abs(claim))
            assert np.all(gap <= claim + tol), (theta, gap - claim)
            checked += 1
    return checked


@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("implicit", [True, False])
def test_box_rows_bound_the_true_step_for_every_theta_of_the_box(case: str, implicit: bool) -> None:
    """Vertices and random interior points of the box (and of random sub-boxes), on linear coordinates, a chain and the
    light arm (armature, tendons, springs, known damping), both damping treatments."""
    xml, joints, box, make_sets = CASES[case]()
    model = _model(xml, 0.005, implicit)
    rng = np.random.default_rng(7)
    checked = _check_case(model, joints, box, make_sets(model), rng, states=8, speed=2.0)  # type: ignore[operator]
    assert checked >= 8 * 10


@pytest.mark.parametrize("case", ["two_link", "light_arm"])
def test_refined_box_rows_bound_the_true_step_for_every_theta_of_the_box(case: str) -> None:
    """Refined box rows (the pieces of missed barriers cut: mass intervals halved, the damping that spreads the step most
    halved): still sound at the box's vertices and inside it, on a chain without fixed inertia and on the light arm
    (armature, known damping)."""
    xml, joints, box, make_sets = CASES[case]()
    model = _model(xml, 0.005, True)
    rng = np.random.default_rng(11)
    checked = _check_case(model, joints, box, make_sets(model), rng, states=4, speed=2.0, refine=True)  # type: ignore[operator]
    assert checked >= 4 * 10


def test_box_rows_refine_only_the_pieces_of_missed_barriers() -> None:
    """Refinement cuts a piece only where a barrier's row is above zero, at most MAX_DEPTH times, and only lowers the
    rows; the builder's box rows (level 0) never cut, and it has no level 1 (module euler_lagrange_rows: refinement
    there led gen3's robust run elsewhere)."""
    from iclsafe.dynamics.vertex_rows import MAX_DEPTH

    xml, joints, box, make_sets = CASES["two_link"]()
    model = _model(xml, 0.005, True)
    dynamics = EulerLagrangeDynamics(model, joints)
    builder = dynamics.bind(make_sets(model))  # type: ignore[operator]
    context = BoundContext(box.center, 0.5 * (box.upper - box.lower), float(box.diameter) / 2, box.lower.copy())
    rng = np.random.default_rng(5)
    cut_somewhere = False
    for _ in range(6):
        dynamics.update(rng.uniform(-1.0, 1.0, 2), rng.uniform(-3.0, 3.0, 2), 0.0)
        coarse = VertexStepRows(EulerLagrangeStepRows(builder, context), context)  # (the builder's level 0, built as `fine`)
        fine = VertexStepRows(EulerLagrangeStepRows(builder, context), context, refine=True)
        assert builder.box_rows(context, 0) is not None and builder.box_rows(context, 1) is None
        u = rng.uniform(dynamics.u_lower, dynamics.u_upper)
        W0 = coarse.at(u).a @ u + coarse.at(u).c
        rows = fine.at(u)
        W1 = rows.a @ u + rows.c
        n0 = len(coarse.pieces)  # type: ignore[attr-defined]
        depths = [p.depth for p in fine.pieces]  # type: ignore[attr-defined]
        assert max(p.depth for p in coarse.pieces) == 0 and max(depths) <= MAX_DEPTH  # type: ignore[attr-defined]
        if np.all(W0 <= 0.0):
            assert len(depths) == n0 and max(depths) == 0  # nothing missed: nothing cut
            np.testing.assert_array_equal(W1, W0)
        else:
            cut_somewhere |= len(depths) > n0
            # the cut pieces' vertices lie in their parents' (1/s, d/s) boxes and their hulls are narrower
            assert np.all(W1 <= W0 + 1e-9 * (1.0 + np.abs(W0))), W1 - W0
            print("W0", W0.max(), "W1", W1.max(), "pieces", len(depths))
    assert cut_somewhere


def _bare_panda() -> tuple[mujoco.MjModel, tuple[str, ...], Box, list]:  # type: ignore[type-arg]
    from iclsafe.scenarios.panda import PandaConfig, barrier_sets
    from models import panda_with_motors

    model = panda_with_motors()  # (torque motors: a servo's implicit velocity gain would add dt kv of inertia)
    model.dof_armature[:] = 0.0  # the arms that ship none
    joints = ("joint5", "joint6", "joint7")  # the wrist: inertia comparable to dt * damping
    config = PandaConfig(uncertain_joints=joints)
    return model, joints, Box([12.0, 0.0, 0.0, 0.0], [22.0, 2.0, 2.0, 2.0]), barrier_sets(model, config)


def _per_mass(value: np.ndarray, box: Box) -> np.ndarray:
    """What a row bounding ``s (psi' - target)`` for every mass of the box says of ``psi' - target``."""
    return np.where(value <= 0.0, value / box.upper[0], value / box.lower[0])


def test_box_rows_on_a_seven_joint_arm_without_armature_are_sound_and_as_tight_as_the_box() -> None:
    """The 7-joint arm (chains: table and sphere on the hand, every joint limit) with no armature and its wrist's
    dampings uncertain: sound at the box's vertices and inside it, and far closer to the true worst case over the box
    than the rows linearised at the box's centre."""
    model, joints, box, sets = _bare_panda()
    rng = np.random.default_rng(3)
    _check_case(model, joints, box, sets, rng, states=3, speed=1.0, thetas_inside=4)

    dynamics = EulerLagrangeDynamics(model, joints)
    builder = dynamics.bind(sets)
    filt = SafetyFilter(box, dynamics.u_lower, dynamics.u_upper, mode="robust")
    context = filt.context(box.center, float(box.diameter))
    over_box, over_centre = [], []
    for _ in range(3):
        q = np.array([0.0, 0.0, 0.0, -1.57079, 0.0, 1.57079, -0.7853]) + rng.uniform(-0.3, 0.3, 7)
        v = rng.uniform(-1.0, 1.0, 7)
        u = 0.3 * rng.uniform(dynamics.u_lower, dynamics.u_upper)
        dynamics.update(q, v, 0.0)
        rows = builder.box_rows(context).at(u)  # type: ignore[union-attr]
        centre = builder.prepare(context).at(u)
        W = _per_mass(rows.a @ u + rows.c, box)
        W_centre = _per_mass(centre.a @ u + filt.bound(centre.phi, box.center, float(box.diameter)) + centre.c, box)
        worst = np.max([
            _true_lifting(builder, dynamics, model, joints, np.array(t), q, v, u) - rows.target
            for t in itertools.product(*zip(box.lower, box.upper))
        ], axis=0)
        over_box.append(W - worst)
        over_centre.append(W_centre - worst)
    over_box_a, over_centre_a = np.concatenate(over_box), np.concatenate(over_centre)
    assert np.all(over_box_a >= -1e-9)  # (sound at the vertices)
    # above the true worst over the box, summed over the rows: the box rows 1.87, the centre's 9.68 (measured at these
    # states, at 0.3 of the torque box: accelerations of hundreds of rad/s^2 on the wrist, where the mass's own remainder
    # and the curvature between the vertices grow with the motion)
    assert over_box_a.sum() <= 0.25 * over_centre_a.sum(), (over_box_a.sum(), over_centre_a.sum())


def test_damping_vertices_skip_dampings_without_deviation() -> None:
    context = BoundContext(np.array([2.0, 0.5, 1.0, 0.2]), np.array([0.5, 0.5, 0.0, 0.1]), 1.0, np.array([1.5, 0.0, 1.0, 0.1]))
    vertices = damping_vertices(context)
    assert len(vertices) == 4
    assert {tuple(v) for v in vertices} == {(2.0, d1, 1.0, d3) for d1 in (0.0, 1.0) for d3 in (0.1, 0.30000000000000004)}


@pytest.mark.parametrize("seed", range(6))
def test_local_chain_bounds_hold_along_the_step(seed: int) -> None:
    """``||d^n y / d tau^n|| <= d_n`` on ``q + tau delta``, ``tau in [0, 1]``, for the local chain bounds (the point's
    distance to each hinge axis at ``q``), by finite differences of MuJoCo's site position on the 7-joint arm (the hand,
    every world axis), with the wrist moving most; and never above the reach-based bounds."""
    from iclsafe.barriers import SitePosition
    from iclsafe.barriers.coordinates import chain_bounds, local_chain_bounds

    model, _, _, _ = _bare_panda()
    rng = np.random.default_rng(seed)
    coords = SitePosition("hand", "xyz")
    coords.bind(model)
    data = mujoco.MjData(model)
    q0 = rng.uniform(model.jnt_range[:, 0], model.jnt_range[:, 1])
    delta = rng.uniform(-1.0, 1.0, model.nv) * np.array([1e-3] * 4 + [1e-2] * 3) * rng.uniform(0.1, 10.0)
    data.qpos[:] = q0
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    coords.position_jacobian(model, data)
    d1, d2 = local_chain_bounds(coords.point_jacobian(), float(coords.reach_bound), coords.hinge_mask, coords.slide_mask, np.abs(delta))
    g1, g2, _ = chain_bounds(float(coords.reach_bound), coords.hinge_mask, coords.slide_mask, np.abs(delta), True)
    assert d1 <= g1 and d2 <= g2
    taus = np.linspace(0.0, 1.0, 401)
    ys = []
    for tau in taus:
        data.qpos[:] = q0 + tau * delta
        mujoco.mj_kinematics(model, data)
        ys.append(data.site_xpos[coords._site_id].copy())
    y = np.array(ys)
    dtau = taus[1] - taus[0]
    y1 = np.gradient(y, dtau, axis=0)
    y2 = np.gradient(y1, dtau, axis=0)
    n1, n2 = (np.linalg.norm(v[3:-3], axis=1).max() for v in (y1, y2))
    assert n1 <= d1 * (1 + 1e-3) + 1e-14 / dtau, (n1, d1)
    assert n2 <= d2 * (1 + 1e-3) + 1e-13 / dtau**2, (n2, d2)


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_compiled_vertex_rows_equal_the_rows_built_one_vertex_at_a_time(case: str) -> None:
    """The builder's box rows (a fused table: every vertex's rows and the curvature between them in one compiled call,
    iclsafe.dynamics._vertex_kernels) against the same rows built from one step object per vertex in Python (the
    derivation as the module docstring writes it): the largest row per barrier and every plane, at random states,
    boxes and inputs, equal to rounding."""
    xml, joints, box, make_sets = CASES[case]()
    model = _model(xml, 0.005, True)
    dynamics = EulerLagrangeDynamics(model, joints)
    builder = dynamics.bind(make_sets(model))  # type: ignore[operator]
    rng = np.random.default_rng(13)
    compared = 0
    for k in range(4):
        dynamics.update(rng.uniform(-0.5, 0.5, model.nq), rng.uniform(-2.0, 2.0, model.nv), 0.0)
        context = _box_context(box, rng, whole=k % 2 == 0)
        compiled = builder.box_rows(context)
        one_by_one = VertexStepRows(EulerLagrangeStepRows(builder, context), context)
        assert compiled is not None and compiled._compiled is not None and one_by_one._compiled is None  # type: ignore[attr-defined]
        for _ in range(3):
            u = 0.5 * rng.uniform(dynamics.u_lower, dynamics.u_upper)
            fast, slow = compiled.at(u), one_by_one.at(u)
            for field in ("a", "c", "remainder", "psi_next", "c_u", "h", "psi", "target"):
                x, y = getattr(fast, field), getattr(slow, field)
                np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12 * float(np.max(np.abs(y), initial=1.0)), err_msg=field)
            for x, y in zip(compiled.planes(u), one_by_one.planes(u)):  # type: ignore[attr-defined]
                np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12 * float(np.max(np.abs(y), initial=1.0)))
            compared += 1
    assert compared == 12
