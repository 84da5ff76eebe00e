"""``integrator="implicitfast"``, as most arm models ship it: accepted where its step is the Euler step with implicit
joint damping (checked per model against MuJoCo), refused with the measured gap where it is not."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np
import pytest

from conftest import MODELS
from iclsafe import mjcf
from iclsafe.dynamics import EulerLagrangeDynamics
from iclsafe.exceptions import ModelError
from iclsafe.plants import MujocoPlant
from iclsafe.scenarios import light_arm, panda, point_mass, two_link_arm
from models import panda_with_motors

FAST = int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
SCENARIOS: dict[str, tuple[Callable[..., Any], str, float]] = {
    "point_mass": (point_mass, "point_mass.xml", 2.0),
    "two_link_arm": (two_link_arm, "two_link_arm.xml", 2.0),
    "light_arm": (light_arm, "light_arm.xml", 4.0),
    "panda": (panda, "panda.xml", 1.0),
}


def _euler(file: str) -> mujoco.MjModel:
    """The shipped model, stepped by Euler: the 7-joint arm, which ships implicitfast and position servos, as its
    torque-motor Euler variant (tests/models.py; its servos' implicitfast step is tests/test_servos.py's)."""
    return panda_with_motors() if file == "panda.xml" else mjcf.load_model(MODELS / file)


def _fast(file: str) -> mujoco.MjModel:
    model = _euler(file)
    model.opt.integrator = FAST
    return model


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_an_implicitfast_model_runs_the_same_steps_as_its_euler_twin(name: str) -> None:
    """The shipped models with integrator="implicitfast" instead of Euler: accepted (their implicitfast step is the
    Euler step, gap 0), and a closed-loop run in icl mode gives the Euler run's inputs, barrier values and estimates
    bit for bit, on every step."""
    build, file, duration = SCENARIOS[name]
    fast = _fast(file)
    assert mjcf.implicitfast_gap(fast) == 0.0 and mjcf.implicit_damping(fast)
    runs = []
    for model in (_euler(file), fast):
        scenario = build(model, mode="icl")
        assert scenario.loop.plant.model.opt.integrator == model.opt.integrator  # (the plant steps the model's own integrator)
        result = scenario.run(duration, keep_trace=True)
        assert result.summary.status == "completed" and result.summary.barrier_violation_steps == 0
        trace = result.trace
        runs.append({k: getattr(trace, k)[: trace.steps].copy() for k in ("u", "h", "theta_hat", "q", "v")})
    for key in runs[0]:
        assert np.array_equal(runs[0][key], runs[1][key]), key


@pytest.mark.parametrize("file", sorted(p.name for p in MODELS.glob("*.xml")))
def test_every_shipped_model_is_the_same_step_under_implicitfast(file: str) -> None:
    """Every model in models/ under implicitfast steps as its Euler twin: bit for bit with motors (its step is the
    Euler step with implicit joint damping); the 7-joint arm as shipped, with position servos, to round-off (the twin
    carries each servo's kv as joint damping, summed in another order: measured 1.2e-15 of the step)."""
    assert mjcf.implicitfast_gap(_fast(file)) == 0.0
    shipped = mjcf.load_model(MODELS / file)
    if int(shipped.opt.integrator) == FAST:
        assert mjcf.has_servos(shipped) and mjcf.implicitfast_gap(shipped) <= 1e-14


def test_the_icl_data_equation_holds_for_implicitfast_with_eulerdamp_disabled() -> None:
    """implicitfast integrates joint damping implicitly whatever ``eulerdamp`` says; the data equation follows it
    (Y theta_true = z to round-off under MuJoCo's implicitfast step, on random states and inputs)."""
    model = _fast("light_arm.xml")
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP)
    for j in range(model.njnt):
        model.jnt_limited[j] = 0  # (random states would reach the ranges)
    joints = ["shoulder", "elbow"]
    plant, dynamics = MujocoPlant(model, joints), EulerLagrangeDynamics(model, joints)
    assert dynamics.implicit == 1.0
    theta, rng, worst = plant.true_theta(), np.random.default_rng(0), 0.0
    for _ in range(100):
        q, v = rng.uniform(-1.5, 1.5, model.nq), rng.uniform(-3.0, 3.0, model.nv)
        plant.reset(q, v)
        dynamics.update(q, v, 0.0)
        applied = plant.step(rng.uniform(dynamics.u_lower, dynamics.u_upper))
        Y, z = dynamics.icl_increment(applied, *plant.state())
        worst = max(worst, float(np.max(np.abs(Y @ theta - z))))
    assert 0.0 < worst <= 1e-9


_TENDON_DAMPED = """
<mujoco>
  <option timestep="0.002" integrator="implicitfast"><flag contact="disable"/></option>
  <worldbody>
    <body name="a"><joint name="j1" type="hinge" axis="0 1 0" damping="0.5"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1"/>
      <body name="b" pos="0.3 0 0"><joint name="j2" type="hinge" axis="0 1 0" damping="0.5"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1"/></body></body>
  </worldbody>
  <tendon><fixed name="t" damping="2"><joint joint="j1" coef="1"/><joint joint="j2" coef="0.5"/></fixed></tendon>
  <actuator><motor joint="j1" ctrlrange="-5 5"/><motor joint="j2" ctrlrange="-5 5"/></actuator>
</mujoco>
"""


def test_implicitfast_is_refused_with_its_gap_where_it_is_another_step() -> None:
    """Damping on a tendon: Euler applies it explicitly, implicitfast implicitly; the refusal names the integrator,
    the gap it measured and what to do. The same model with the Euler integrator is accepted."""
    model = mjcf.load_model(_TENDON_DAMPED, is_xml=True)
    gap = mjcf.implicitfast_gap(model)
    assert gap > 1e-6
    with pytest.raises(ModelError, match=r"integrator implicitfast steps this model .* away from the Euler step .*"
                                         r'move the damping to the joints, or set <option integrator="Euler"/>') as refused:
        mjcf.check_supported(model, ["j1"])
    assert f"{gap:.2g}" in str(refused.value)
    model.opt.integrator = int(mujoco.mjtIntegrator.mjINT_EULER)
    mjcf.check_supported(model, ["j1"])


@pytest.mark.parametrize("integrator", ["implicit", "RK4"])
def test_other_integrators_are_refused_naming_the_two_that_work(integrator: str) -> None:
    model = mjcf.load_model(MODELS / "panda.xml")
    model.opt.integrator = int(getattr(mujoco.mjtIntegrator, f"mjINT_{integrator.upper()}"))
    with pytest.raises(ModelError, match=rf'integrator {integrator.upper()} is not supported: .* set <option integrator="implicitfast"/> '
                                         r'or <option integrator="Euler"/>'):
        mjcf.check_supported(model, ["joint1"])
