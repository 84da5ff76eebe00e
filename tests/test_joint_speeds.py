"""Joint speed limits (``barriers.joint_speed_barriers``): the rows' lifting of the two half-planes is the speed margin
itself, and the filter keeps ``|v_j| <= w_j + eps |q_j|`` on every physics step, in robust mode over the whole box,
where the nominal alone goes more than twice as fast."""

from __future__ import annotations

import numpy as np
import pytest

from iclsafe import ConfigurationError, mjcf
from iclsafe.barriers import BarrierSet, HalfPlane, Linear, SitePosition, joint_speed_barriers
from iclsafe.barriers.joint_speeds import SPEED_TILT
from iclsafe.control import ComputedTorque, EllipticSpiral
from iclsafe.parameters import Box
from iclsafe.scenarios import POINT_MASS_MODEL, EstimatorSettings, ModelSpec, mujoco_scenario

LIMIT = 0.6  # [m/s]


def _point_mass(mode: str, speed_limit: float | None):  # type: ignore[no-untyped-def]
    model = mjcf.load_model(POINT_MASS_MODEL)
    walls = BarrierSet([HalfPlane([1.0, 0.0], 1.5, name="right")], SitePosition("center", "xy"), gamma=Linear(5.0), lift_gain=5.0)
    sets = [walls] if speed_limit is None else [walls, joint_speed_barriers(["x", "y"], speed_limit, gamma=Linear(20.0))]
    reference = EllipticSpiral(radii=(1.0, 0.8), omega=2.0, growth=1.0, max_scale=1.0)  # up to ~2 m/s
    return mujoco_scenario(
        "speed", ModelSpec(model, ["x", "y"], initial_q=[0.0, 0.0]), sets, ComputedTorque(reference, kp=100.0, kd=20.0),
        Box([1.0, 0.0, 0.0], [3.0, 1.5, 1.5]), mode=mode, estimator=EstimatorSettings(gain=10.0),
    )


@pytest.mark.parametrize("mode", ["robust", "icl", "oracle"])
def test_every_step_keeps_the_speed_limit_where_the_nominal_alone_does_not(mode: str) -> None:
    if mode == "robust":  # (the nominal and the wall are the same in every mode)
        free = _point_mass(mode, None).run(3.0, keep_trace=True).trace
        assert np.abs(free.v[: free.steps]).max() > 2.0 * LIMIT  # the nominal alone goes well past the limit
    result = _point_mass(mode, LIMIT).run(3.0, keep_trace=True)
    trace, summary = result.trace, result.summary
    n = trace.steps
    assert summary.status == "completed" and summary.infeasible_steps == 0 and summary.barrier_violation_steps == 0
    # the state after every step: its speed within the limit, tilted by eps |q| (module doc of joint_speeds)
    allowed = LIMIT + SPEED_TILT * np.abs(trace.q[:n]) + 1e-9
    assert np.all(np.abs(trace.v[:n]) <= allowed)
    assert np.abs(trace.v[:n]).max() > 0.98 * LIMIT  # and the limit is what binds
    # the rows' lifting of the four half-planes is the speed margin: +-v_j - w -+ ... exactly
    psi = trace.psi[:n, 1:]
    q, v = trace.q[:n], trace.v[:n]
    expected = np.stack([v[:, 0] - LIMIT + SPEED_TILT * q[:, 0], -v[:, 0] - LIMIT - SPEED_TILT * q[:, 0],
                         v[:, 1] - LIMIT + SPEED_TILT * q[:, 1], -v[:, 1] - LIMIT - SPEED_TILT * q[:, 1]], axis=1)
    np.testing.assert_allclose(psi, expected, rtol=0, atol=1e-8)


def test_the_speed_barriers_are_named_and_refuse_bad_limits_in_one_line() -> None:
    bset = joint_speed_barriers(["x", "y"], [0.5, 2.0])
    assert bset.names == ("x_speed_max", "x_speed_min", "y_speed_max", "y_speed_min")
    assert bset.lift_gain == SPEED_TILT and [b.offset for b in bset.barriers] == [0.5 / SPEED_TILT] * 2 + [2.0 / SPEED_TILT] * 2
    with pytest.raises(ConfigurationError, match=r"speed_limit must be > 0 and finite, one for every joint or one per joint \(2 for \['x', 'y'\]\), got \[1.0, 0.0\]"):
        joint_speed_barriers(["x", "y"], [1.0, 0.0])
    with pytest.raises(ConfigurationError, match=r"one per joint \(2 for \['x', 'y'\]\), got \[1.0, 2.0, 3.0\]"):
        joint_speed_barriers(["x", "y"], [1.0, 2.0, 3.0])
    with pytest.raises(ConfigurationError, match=r"joints must be distinct and at least one, got \['x', 'x'\]"):
        joint_speed_barriers(["x", "x"], 1.0)
    for tilt in (0.5, 1e-9, 5e-324):
        with pytest.raises(ConfigurationError, match=rf"tilt must be in \[1e-6, 0.1\] 1/s .*got {tilt!r}$"):
            joint_speed_barriers(["x"], 1.0, tilt=tilt)


def test_the_check_advice_leaves_a_speed_limit_alone() -> None:
    """The check's gain advice scales every other set's gains and not a speed limit's: there the lifting gain is the
    limit's scale (x4 would allow four times the speed), and the class-K gain is the approach to it."""
    from iclsafe.scenarios.check import _gain_fixes

    walls = BarrierSet([HalfPlane([1.0, 0.0], 1.5, name="right")], SitePosition("center", "xy"), gamma=Linear(5.0), lift_gain=6.0)
    speeds = joint_speed_barriers(["x", "y"], LIMIT, gamma=Linear(20.0))
    fixes = _gain_fixes([walls, speeds], 4.0)
    assert not isinstance(fixes, str)
    assert [fix.value for fix in fixes] == [((20.0, 6.0), None), ((5.0, 24.0), None), ((20.0, 24.0), None)]
    assert all("speed" not in fix.description for fix in fixes)
    assert _gain_fixes([speeds], 4.0) == "raised class-K or lifting gains: every barrier set is a speed limit, whose gains are the limit itself"
    # a set that mixes a speed limit with other barriers keeps its gains too (x4 on its lift would be 4x the limit)
    mixed = BarrierSet([*speeds.barriers, HalfPlane([1.0, 0.0], 2.0, name="x_max")], speeds.coordinates, gamma=Linear(20.0),
                       lift_gain=speeds.lift_gain)
    assert [fix.value for fix in _gain_fixes([walls, mixed], 4.0)] == [((20.0, 6.0), None), ((5.0, 24.0), None), ((20.0, 24.0), None)]
