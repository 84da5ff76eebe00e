"""The feasibility oracle (iclsafe/feasibility.py): independent of the rows, it steps MuJoCo itself."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import MODELS
from iclsafe import mjcf
from iclsafe.feasibility import FeasibilityOracle
from iclsafe.scenarios import TWO_LINK_ARM_MODEL, panda, two_link_arm


def _rows_at(loop, q, v):  # type: ignore[no-untyped-def]
    loop.plant.reset(q, v)
    loop.dynamics.update(q, v, 0.0)
    filt = loop.safety_filter
    return filt(loop.row_builder, np.clip(np.zeros(filt.u_lower.size), filt.u_lower, filt.u_upper), loop.estimator.theta_hat, loop.estimator.theta_ub)


def test_the_oracle_finds_what_the_filter_finds_and_measures_it_on_mujocos_step() -> None:
    """The 7-joint arm, oracle filter, random states near home: wherever the filter's rows accept an input,
    the oracle finds one too, and its margins are T - psi' of a real MuJoCo step (recomputed here)."""
    import mujoco

    scenario = panda(mode="oracle")
    loop = scenario.loop
    oracle = FeasibilityOracle([loop.plant.model], loop.barrier_sets, loop.dynamics.u_lower, loop.dynamics.u_upper)
    rng = np.random.default_rng(4)
    q0 = loop.initial_state[0]
    checked = 0
    for _ in range(8):
        q = q0 + rng.uniform(-0.3, 0.3, q0.size)
        v = rng.uniform(-1.0, 1.0, q0.size)
        result = _rows_at(loop, q, v)
        found = oracle.check(q, v, result.u)
        assert found.feasible >= (not result.infeasible)
        # the filter's own input, measured by the oracle: every target met (the rows' promise)
        if not result.infeasible:
            h, psi, target = oracle.targets(q, v)
            np.testing.assert_allclose(target, result.rows.target, rtol=1e-9, atol=1e-9)
            np.testing.assert_allclose(psi, result.rows.psi, rtol=1e-9, atol=1e-9)
            assert oracle.margins(q, v, result.u, target, h).min() >= -1e-9
            checked += 1
        # the oracle's margins are MuJoCo's: step a fresh copy of the truth with its input
        data = mujoco.MjData(loop.plant.model)
        data.qpos[:], data.qvel[:], data.ctrl[:] = q, v, found.u
        mujoco.mj_step(loop.plant.model, data)
        mujoco.mj_kinematics(loop.plant.model, data)
        h1 = np.array([float(b.value(s.coordinates.position(loop.plant.model, data))) + s.margin for s in loop.barrier_sets for b in s.barriers])
        h, _, target = oracle.targets(q, v)
        lift = np.array([s.lift_gain for s in loop.barrier_sets for _ in s.barriers])
        psi1 = (h1 - h) / loop.dynamics.dt + lift * h1
        np.testing.assert_allclose(found.margins, target - psi1, rtol=1e-9, atol=1e-9)
    assert checked >= 4


def test_a_state_no_input_can_save_is_infeasible_for_the_oracle_and_the_filter(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Weak motors (+-2 N m) and the elbow 2 mrad from its barrier at 3 rad/s: no input meets the barrier's target, the
    filter says infeasible, and the oracle's search of the whole box finds nothing either."""
    weak = (MODELS / "two_link_arm.xml").read_text().replace('ctrlrange="-40 40"', 'ctrlrange="-2 2"').replace('ctrlrange="-25 25"', 'ctrlrange="-2 2"')
    path = tmp_path / "weak.xml"
    path.write_text(weak)
    scenario = two_link_arm(path, mode="oracle")
    loop = scenario.loop
    elbow = [b for b in loop.barrier_sets[1].barriers if b.name == "elbow_max"][0]
    q = loop.initial_state[0].copy()
    q[1] = elbow.offset - 0.002  # 2 mrad inside the barrier, moving at 3 rad/s towards it: it crosses within a step
    v = np.array([0.0, 3.0])
    result = _rows_at(loop, q, v)
    assert result.infeasible
    oracle = FeasibilityOracle([loop.plant.model], loop.barrier_sets, loop.dynamics.u_lower, loop.dynamics.u_upper)
    found = oracle.check(q, v, result.u)
    assert not found.feasible and found.margin < -0.1
    names = loop.barrier_names
    assert names[int(np.argmin(found.margins))] == "elbow_max"


def test_every_model_must_be_met_at_once() -> None:
    """Two truths (the arm at 1.5 and at 3 kg): an input that meets the targets of one need not meet both,
    and the oracle over both is never more feasible than over either."""
    from iclsafe.scenarios.mujoco_truth import model_with_truth

    scenario = two_link_arm(mode="oracle")
    loop = scenario.loop
    light, heavy = (model_with_truth(TWO_LINK_ARM_MODEL, ["shoulder", "elbow"], [s, 0.4, 0.2]) for s in (1.5, 3.0))
    lo, hi = loop.dynamics.u_lower, loop.dynamics.u_upper
    both = FeasibilityOracle([light, heavy], loop.barrier_sets, lo, hi)
    singles = [FeasibilityOracle([m], loop.barrier_sets, lo, hi) for m in (light, heavy)]
    rng = np.random.default_rng(2)
    q0 = loop.initial_state[0]
    for _ in range(5):
        q, v = q0 + rng.uniform(-0.2, 0.2, 2), rng.uniform(-2.0, 2.0, 2)
        joint = both.check(q, v)
        assert joint.margin <= min(o.check(q, v).margin for o in singles) + 1e-9
    with pytest.raises(Exception, match="at least one model"):
        FeasibilityOracle([], loop.barrier_sets, lo, hi)
    assert mjcf.input_limits(light)[1].tolist() == hi.tolist()
