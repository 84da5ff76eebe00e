"""Position servos (an actuator with a fixed gain and an affine bias) as known terms, checked against MuJoCo's step.

A ``<position kp kv>`` servo on a joint of gear ``g`` applies ``g (kp ctrl - kp g q - kv g v)``: its input map
is ``B = g kp`` and its force at ctrl 0, ``-g^2 kp q - g^2 kv v``, a known force (``mjcf.servo_terms``); under
implicitfast the ``kv`` part is integrated implicitly, as joint damping is. The filter's input is the servo's own
``ctrl`` (its target), inside its ``ctrlrange``.
"""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from iclsafe import mjcf
from iclsafe.dynamics import EulerLagrangeDynamics, RigidBodyDynamics
from iclsafe.exceptions import ModelError
from iclsafe.plants import MujocoPlant

SERVO_ARM = """
<mujoco>
  <option timestep="0.002" integrator="{integrator}" gravity="0 0 -9.81"><flag contact="disable"/></option>
  <worldbody>
    <body name="upper"><joint name="shoulder" type="hinge" axis="0 1 0" damping="0.4" armature="0.02"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03" mass="1.2"/>
      <body name="fore" pos="0.3 0 0"><joint name="elbow" type="hinge" axis="0 1 0" damping="0.2" stiffness="0.5"/>
        <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.025" mass="0.6"/></body></body>
  </worldbody>
  <actuator>
    <position name="p_shoulder" joint="shoulder" kp="60" kv="{kv}" ctrlrange="-3 3"/>
    <general name="g_elbow" joint="elbow" gear="2" gainprm="25" biastype="affine" biasprm="0.5 -25 -1.5" ctrlrange="-2 2"/>
  </actuator>
</mujoco>
"""
CASES = [("Euler", "4"), ("implicitfast", "4"), ("Euler", "0"), ("implicitfast", "0")]
FORMS = ["euler-lagrange", "rigid-body"]


def _arm(integrator: str, kv: str) -> mujoco.MjModel:
    return mjcf.load_model(SERVO_ARM.format(integrator=integrator, kv=kv), is_xml=True)


def _form(form: str, integrator: str, kv: str) -> tuple[MujocoPlant, EulerLagrangeDynamics | RigidBodyDynamics, np.ndarray]:
    """The servo arm's plant, the dynamics form and its true theta: the mass scale and dampings, or the forearm's ten
    parameters and dampings (both joints' dampings uncertain)."""
    model, joints = _arm(integrator, kv), ["shoulder", "elbow"]
    plant = MujocoPlant(model, joints)
    if form == "euler-lagrange":
        return plant, EulerLagrangeDynamics(model, joints), plant.true_theta()
    dynamics = RigidBodyDynamics(model, {"fore": "full"}, joints)
    return plant, dynamics, dynamics.true_theta(model)


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize(("integrator", "kv"), CASES)
def test_the_icl_data_equation_holds_under_mujocos_step_with_servos(integrator: str, kv: str, form: str) -> None:
    """``Y theta_true = z`` to round-off for random states and targets, with the servos' bias a known force."""
    plant, dynamics, theta = _form(form, integrator, kv)
    np.testing.assert_allclose(dynamics.B, np.diag([60.0, 50.0]), rtol=1e-12)  # (g kp: the bias is not in B)
    rng, worst = np.random.default_rng(0), 0.0
    for _ in range(200):
        q, v = rng.uniform(-1.5, 1.5, 2), rng.uniform(-3.0, 3.0, 2)
        plant.reset(q, v)
        dynamics.update(q, v, 0.0)
        applied = plant.step(rng.uniform(dynamics.u_lower, dynamics.u_upper))
        Y, z = dynamics.icl_increment(applied, *plant.state())
        worst = max(worst, float(np.max(np.abs(Y @ theta - z))) / (1.0 + float(np.max(np.abs(z)))))
    assert 0.0 < worst <= 1e-12, worst


@pytest.mark.parametrize("form", FORMS)
@pytest.mark.parametrize(("integrator", "kv"), CASES)
def test_the_controllers_torque_is_mapped_to_the_servos_target(integrator: str, kv: str, form: str) -> None:
    """``u = inverse_dynamics(a, theta_true)`` is a target that, applied to MuJoCo's step, realises the acceleration."""
    plant, dynamics, theta = _form(form, integrator, kv)
    model = plant.model
    rng, worst = np.random.default_rng(1), 0.0
    for _ in range(50):
        q, v = rng.uniform(-1.0, 1.0, 2), rng.uniform(-1.0, 1.0, 2)
        plant.reset(q, v)
        dynamics.update(q, v, 0.0)
        command = rng.uniform(-3.0, 3.0, 2)
        u = dynamics.inverse_dynamics(command, theta)
        assert np.all((u > dynamics.u_lower) & (u < dynamics.u_upper)), u
        plant.step(u)
        worst = max(worst, float(np.max(np.abs((plant.state()[1] - v) / model.opt.timestep - command))))
    assert worst <= 1e-9, worst


def test_implicitfast_with_a_servos_velocity_gain_is_its_euler_twin() -> None:
    """implicitfast integrates a servo's kv implicitly: the model is the Euler step with kv as joint damping, to
    round-off (the forces are summed in another order), and accepted; a servo's kv on a tendon would not be."""
    model = _arm("implicitfast", "4")
    assert 0.0 <= mjcf.implicitfast_gap(model) <= mjcf.IMPLICITFAST_TOLERANCE
    mjcf.check_supported(model, ["shoulder"])


def _servo_two_link_arm(forcerange: bool) -> mujoco.MjModel:
    """The shipped two-link arm, implicitfast, its motors replaced by position servos (kp 100 kv 5, kp 60 kv 3), with
    the motors' torque limits as forceranges or none."""
    from conftest import MODELS

    limits = (' forcerange="-40 40"', ' forcerange="-25 25"') if forcerange else ("", "")
    text = (MODELS / "two_link_arm.xml").read_text().replace('integrator="Euler"', 'integrator="implicitfast"')
    text = text.replace('<motor name="shoulder" joint="shoulder" gear="1" ctrlrange="-40 40"/>',
                        f'<position name="shoulder" joint="shoulder" kp="100" kv="5" ctrlrange="-2.2 2.2"{limits[0]}/>')
    text = text.replace('<motor name="elbow" joint="elbow" gear="1" ctrlrange="-25 25"/>',
                        f'<position name="elbow" joint="elbow" kp="60" kv="3" ctrlrange="-3.2 3.2"{limits[1]}/>')
    return mjcf.load_model(text, is_xml=True)


def test_a_servo_run_stays_safe() -> None:
    """A closed loop on the servo arm: the two-link scenario's barriers and controller, the filter's input the
    servos' targets; icl mode, 3 s, every step safe and feasible."""
    from iclsafe.scenarios import two_link_arm

    scenario = two_link_arm(_servo_two_link_arm(forcerange=False), mode="icl")
    np.testing.assert_allclose(scenario.loop.dynamics.B, np.diag([100.0, 60.0]), rtol=1e-12)  # type: ignore[attr-defined]
    summary = scenario.run(3.0).summary
    assert summary.status == "completed" and summary.barrier_violation_steps == 0 and summary.infeasible_steps == 0
    assert scenario.loop.chunk_refusal == ""  # (servos run in the compiled chunks too)


def _limited_arm(integrator: str = "implicitfast") -> mujoco.MjModel:
    text = SERVO_ARM.format(integrator=integrator, kv="4")
    text = text.replace('ctrlrange="-3 3"/>', 'ctrlrange="-3 3" forcerange="-30 30"/>')
    text = text.replace('biasprm="0.5 -25 -1.5" ctrlrange="-2 2"/>', 'biasprm="0.5 -25 -1.5" ctrlrange="-2 2" forcerange="-12 15"/>')
    return mjcf.load_model(text, is_xml=True)


@pytest.mark.parametrize("integrator", ["Euler", "implicitfast"])
def test_a_force_limited_servos_box_is_the_controls_mujoco_does_not_clip(integrator: str) -> None:
    """At random states the state's input box (EulerLagrangeDynamics.input_box) is where MuJoCo's actuator force is
    gain ctrl + bias unclipped: at each end of a servo's interval that a force limit sets, the force is just inside
    that limit, and the data equation holds there (the servo's velocity gain still implicit) and for controls drawn
    inside the box."""
    model = _limited_arm(integrator)
    joints = ["shoulder", "elbow"]
    plant, dynamics = MujocoPlant(model, joints), EulerLagrangeDynamics(model, joints)
    theta, rng = plant.true_theta(), np.random.default_rng(3)
    force_range = model.actuator_forcerange
    ends, worst = 0, 0.0
    for _ in range(100):
        q, v = rng.uniform(-1.0, 1.0, 2), rng.uniform(-2.0, 2.0, 2)
        plant.reset(q, v)
        dynamics.update(q, v, 0.0)
        box = dynamics.input_box()
        assert box is not None
        lo, hi = box
        assert np.all(lo >= model.actuator_ctrlrange[:, 0]) and np.all(hi <= model.actuator_ctrlrange[:, 1]) and np.all(lo <= hi)
        for a in range(2):
            for end, limit in ((lo[a], force_range[a, 0]), (hi[a], force_range[a, 1])):
                if end in model.actuator_ctrlrange[a]:
                    continue  # (this end is the ctrlrange's)
                ctrl = np.clip(np.zeros(2), lo, hi)
                ctrl[a] = end
                plant.data.ctrl[:] = ctrl
                mujoco.mj_forward(plant.model, plant.data)
                # just inside the limit: MuJoCo drops a servo's implicit velocity gain when its force is at a limit
                inside = (limit - plant.data.actuator_force[a]) * np.sign(limit)
                assert 0.0 < inside <= 1e-7 * (force_range[a, 1] - force_range[a, 0] + abs(plant.data.actuator_force[a])), inside
                plant.reset(q, v)
                applied = plant.step(ctrl)
                Y, z = dynamics.icl_increment(applied, *plant.state())
                worst = max(worst, float(np.max(np.abs(Y @ theta - z))) / (1.0 + float(np.max(np.abs(z)))))
                plant.reset(q, v)
                ends += 1
        plant.reset(q, v)
        applied = plant.step(rng.uniform(lo, hi))
        Y, z = dynamics.icl_increment(applied, *plant.state())
        worst = max(worst, float(np.max(np.abs(Y @ theta - z))) / (1.0 + float(np.max(np.abs(z)))))
    assert ends > 50 and worst <= 1e-12, (ends, worst)


def test_a_force_limited_servo_run_stays_safe_and_its_forces_are_never_clipped() -> None:
    """The two-link scenario on position servos with forcerange: the filter's box is each step's unclipped box, so
    on every step MuJoCo's actuator force is gain ctrl + bias (the ICL data stay exact: no certificate reset), and
    no barrier is crossed."""
    from iclsafe.scenarios import two_link_arm

    scenario = two_link_arm(_servo_two_link_arm(forcerange=True), mode="icl")
    plant = scenario.loop.plant
    clipped = []
    step = plant.step

    def checked(u):  # type: ignore[no-untyped-def]
        applied = step(u)
        force = plant.data.actuator_force  # (the step's force, at the state it started from)
        clipped.append(bool(np.any(np.abs(force) >= np.array([40.0, 25.0]) * (1 + 1e-12))))
        return applied

    plant.step = checked  # type: ignore[method-assign]
    summary = scenario.run(3.0).summary
    assert summary.status == "completed" and summary.barrier_violation_steps == 0 and summary.infeasible_steps == 0
    assert len(clipped) == 3000 and not any(clipped) and summary.certificate_resets == []


@pytest.mark.parametrize(("edit", "message"), [
    (lambda t: t.replace('damping="0.4"', 'damping="0.4" actuatorfrcrange="-40 40"'),
     "servo 'p_shoulder' drives a joint with actuatorfrcrange"),
    (lambda t: t.replace('kp="60" kv="{kv}" ctrlrange="-3 3"/>'.format(kv=4), 'kp="60" kv="4" ctrlrange="-3 3"/>').replace(
        'gainprm="25" biastype="affine"', 'gainprm="-25" biastype="affine" forcerange="-5 5"'),
     "servo 'g_elbow' has forcerange and a gain -25: a force-limited servo needs a gain > 0"),
])
def test_servo_force_limits_the_method_cannot_serve_are_refused(edit, message: str) -> None:  # type: ignore[no-untyped-def]
    text = edit(SERVO_ARM.format(integrator="Euler", kv="4"))
    with pytest.raises(ModelError, match=message.replace("[", r"\[").replace("]", r"\]")):
        EulerLagrangeDynamics(mjcf.load_model(text, is_xml=True), ["shoulder"])


def test_the_rigid_body_forms_input_box_is_the_euler_lagrange_forms() -> None:
    """Force-limited servos give both forms the same box at a state: the one MuJoCo's force limits leave."""
    text = SERVO_ARM.format(integrator="implicitfast", kv="4").replace('ctrlrange="-3 3"', 'ctrlrange="-3 3" forcerange="-6 6"')
    model = mjcf.load_model(text, is_xml=True)
    rigid, lagrange = RigidBodyDynamics(model, {"fore": "full"}, ["elbow"]), EulerLagrangeDynamics(model, ["elbow"])
    q, v = np.array([0.3, -0.4]), np.array([0.5, 1.0])
    boxes = []
    for dynamics in (rigid, lagrange):
        dynamics.update(q, v, 0.0)
        box = dynamics.input_box()
        assert box is not None
        boxes.append((box[0].copy(), box[1].copy()))
    # the shoulder servo: 60 (ctrl - q) - 4 v in [-6, 6], so ctrl in q + (4 v +- 6) / 60
    # (strictly inside, by SERVO_FORCE_INSET: at a limit MuJoCo drops the servo's implicit kv)
    lo, hi = 0.3 + (2.0 - 6.0) / 60.0, 0.3 + (2.0 + 6.0) / 60.0
    assert lo < boxes[0][0][0] < lo + 1e-8 and hi - 1e-8 < boxes[0][1][0] < hi, (boxes[0][0][0] - lo, hi - boxes[0][1][0])
    np.testing.assert_array_equal([boxes[0][0][1], boxes[0][1][1]], [-2.0, 2.0])
    for a, b in zip(boxes[0], boxes[1]):
        np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("forcerange", [False, True])
def test_a_servo_run_in_compiled_chunks_is_the_per_step_run_bit_for_bit(forcerange: bool) -> None:
    """Servos in the compiled chunk (their known force and each step's box computed there, by the functions the
    per-step path calls): the same run step by step and chunked gives the same trace to the bit."""
    from iclsafe.scenarios import two_link_arm

    traces = []
    for chunked in (False, True):
        loop = two_link_arm(_servo_two_link_arm(forcerange), mode="icl").loop
        loop.chunked = chunked
        outcome = loop.run(2.0, keep_trace=True)
        assert outcome.status == "completed" and loop.chunk_refusal == ("" if chunked else "chunked is off")
        assert (outcome.compiled_steps > 1900) == chunked
        traces.append(outcome.trace)
    for name in ("q", "v", "u", "u_nom", "h", "psi", "theta_con", "theta_hat", "theta_ub"):
        assert np.array_equal(getattr(traces[0], name), getattr(traces[1], name)), name
