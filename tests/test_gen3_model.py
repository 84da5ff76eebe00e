"""The shipped 7-joint arm with no armature (models/gen3.xml, the Kinova Gen3 of MuJoCo Menagerie): it loads as
shipped (7 joints, no armature, no damping, the shipped inertials and force ranges), and with known parameters the
oracle keeps every barrier of its ready-made scenario for a short run."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from iclsafe import mjcf
from iclsafe.scenarios import GEN3_MODEL, gen3
from iclsafe.scenarios.gen3 import TOTAL_MASS, Gen3Config

# kinova_gen3/gen3.xml of MuJoCo Menagerie, as copied: (body, mass [kg], principal moments [kg m^2])
SHIPPED = [
    ("base_link", 1.697, (0.00462407, 0.00449437, 0.00207755)),
    ("half_arm_1_link", 1.1636, (0.0113017, 0.011088, 0.00102532)),
    ("forearm_link", 0.9302, (0.00834839, 0.008147, 0.000598606)),
    ("bracelet_link", 0.5, (0.000657336, 0.000587019, 0.000320645)),
]


def _model() -> mujoco.MjModel:
    return mjcf.load_model(GEN3_MODEL)


def test_the_model_is_the_shipped_arm_with_no_armature() -> None:
    m = _model()
    assert (m.njnt, m.nq, m.nu) == (7, 7, 7)
    assert all(m.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE for j in range(m.njnt))
    np.testing.assert_array_equal(m.dof_armature, np.zeros(7))
    np.testing.assert_array_equal(m.dof_damping, np.zeros(7))
    assert m.opt.timestep == 0.002 and m.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    for body, mass, moments in SHIPPED:
        b = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
        assert m.body_mass[b] == pytest.approx(mass, rel=1e-12)
        np.testing.assert_allclose(m.body_inertia[b], moments, rtol=1e-9)
    assert m.body_mass.sum() == pytest.approx(TOTAL_MASS, rel=1e-12)
    # the shipped ranges: joints 2, 4 and 6 limited, 1, 3, 5 and 7 continuous
    np.testing.assert_array_equal(m.jnt_limited.astype(bool), [False, True, False, True, False, True, False])
    np.testing.assert_allclose(m.jnt_range[[1, 3, 5], 1], [2.24, 2.57, 2.09])
    # the shipped forcerange as the torque motors' control range
    lo, hi = mjcf.input_limits(m)
    np.testing.assert_array_equal(hi, [105.0] * 4 + [52.0] * 3)
    np.testing.assert_array_equal(lo, -hi)
    # every geom drawing only
    assert not m.geom_contype.any() and not m.geom_conaffinity.any()


def test_theta_is_the_issue_box_around_the_truth() -> None:
    config = Gen3Config()
    scenario = gen3(mode="oracle", config=config)
    truth = scenario.theta_true
    np.testing.assert_allclose(truth, [TOTAL_MASS, 0.0, 0.0, 0.0], atol=1e-12)
    assert config.theta_lower[0] == pytest.approx(0.8 * TOTAL_MASS) and config.theta_upper[0] == pytest.approx(1.25 * TOTAL_MASS)


def test_a_short_oracle_run_keeps_every_barrier() -> None:
    summary = gen3(mode="oracle").run(0.4).summary
    assert summary.status == "completed" and summary.steps == 200
    assert summary.infeasible_steps == 0 and summary.barrier_violation_steps == 0
    assert summary.max_barrier <= 0.0


def test_the_speed_limit_keeps_robust_feasible_where_the_rows_over_theta_ran_out_without_it() -> None:
    """Robust over the whole of Theta: without a speed limit the filter's corrections spin joints up and from 2.788 s
    no input meets the rows; with the scenario's 1.5 rad/s on every joint (its default) every step is feasible and no
    joint is faster than the limit (tilted by 1e-3 |q_j|, barriers.joint_speeds)."""
    from dataclasses import replace

    from iclsafe.barriers.joint_speeds import SPEED_TILT

    unlimited = gen3(mode="robust", config=replace(Gen3Config(), speed_limit=None)).run(2.9).summary
    assert unlimited.infeasible_steps > 0 and unlimited.first_infeasible["time"] == pytest.approx(2.788)
    result = gen3(mode="robust").run(2.9, keep_trace=True)
    trace, summary = result.trace, result.summary
    assert summary.status == "completed" and summary.infeasible_steps == 0 and summary.barrier_violation_steps == 0
    n = trace.steps
    assert np.all(np.abs(trace.v[:n]) <= Gen3Config().speed_limit + SPEED_TILT * np.abs(trace.q[:n]) + 1e-9)
    assert np.abs(trace.v[:n]).max() > 0.99 * Gen3Config().speed_limit
