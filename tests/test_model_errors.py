"""Models the method cannot serve get a ModelError that says what is unsupported and why."""

from __future__ import annotations

import pytest

from conftest import MODELS
from iclsafe import ModelError
from iclsafe import mjcf
from iclsafe.dynamics import EulerLagrangeDynamics

BASE = (MODELS / "point_mass.xml").read_text()


def dynamics_from(text: str, joints: tuple[str, ...] = ("x", "y")) -> EulerLagrangeDynamics:
    return EulerLagrangeDynamics(mjcf.load_model(text, is_xml=True), list(joints))


@pytest.mark.parametrize(
    ("edit", "joints", "message"),
    [
        (lambda t: t.replace('integrator="Euler"', 'integrator="RK4"'), ("x", "y"), "integrator RK4 is not supported"),
        (lambda t: t.replace('damping="0.3"', 'damping="0.3" frictionloss="0.1"'), ("x", "y"), "joint 'y' has frictionloss 0.1"),
        (lambda t: t.replace('damping="0.3"', 'damping="0.3" stiffness="2" springyield="1"'), ("x", "y"), "yielding or plastic spring"),
        (lambda t: t.replace('<motor name="fx" joint="x" gear="1"', '<motor name="fx" site="center" gear="1 0 0 0 0 0"'), ("x", "y"),
         "actuator 'fx' has a site transmission"),
        (lambda t: t.replace('gravity="0 0 0"', 'gravity="0 0 0" density="1.2"'), ("x", "y"), "fluid forces"),
        (lambda t: t, ("x", "z"), "declared uncertain joint 'z' does not exist in the model; its joints are ['x', 'y']"),
        (lambda t: t, ("x", "x", "y"), "uncertain joint 'x' is declared twice"),
        (lambda t: t.replace('<motor name="fy" joint="y" gear="1" ctrlrange="-20 20"/>', ""), ("x", "y"),
         "uncertain joint 'y' has no actuator acting on it"),
        (lambda t: t.replace('damping="0.8"', 'damping="0.8" actuatorfrcrange="-5 5"').replace(
            "</actuator>", '<motor name="fx2" joint="x" gear="2" ctrlrange="-1 1"/></actuator>'), ("x", "y"),
         "joint 'x' has actuatorfrcrange [-5, 5] and is driven by 2 actuators ['fx', 'fx2']: MuJoCo clips their sum"),
        (lambda t: t.replace("</worldbody>", '</worldbody><equality><joint joint1="x" joint2="y"/></equality>'), ("x", "y"),
         "the model has 1 equality constraint(s) (joint tying 'x' and 'y'): their forces are outside the declared form; "
         "remove each <equality> and what it ties: for a joint coupled to another (a gripper's second finger) delete that joint"),
        (lambda t: t.replace('damping="0.3"', 'damping="0.3" frictionloss="0.1"'), ("x", "y"),
         'remove it (frictionloss="0" on the joint or its default class)'),
        (lambda t: t.replace('damping="0.8"', 'damping="0.8" range="-0.45 0.5"').replace(
            '<motor name="fx" joint="x" gear="1" ctrlrange="-20 20"', '<motor name="fx" joint="x" gear="1" ctrlrange="-0.45 0.5"'),
         ("x", "y"), "motor 'fx' has the range of its joint 'x' as its ctrlrange [-0.45, 0.5]: a position servo's ctrlrange "
                     "(in rad or m) left on a motor would be a torque limit of [-0.45, 0.5]; set the motor's ctrlrange to the "
                     "forces it can give (the servo's forcerange)"),
        (lambda t: t.replace('<motor name="fx" joint="x" gear="1"', '<general name="fx" joint="x" gaintype="affine" gainprm="1 0 1"'),
         ("x", "y"), "actuator 'fx' has a non-fixed gain or a non-affine bias; use <motor> (force = gear * ctrl) or a servo"),
    ],
)
def test_unsupported_feature(edit, joints: tuple[str, ...], message: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ModelError) as err:
        dynamics_from(edit(BASE), joints)
    assert message in str(err.value)


def test_missing_file_and_broken_xml() -> None:
    with pytest.raises(ModelError, match="MJCF file not found: '/nope.xml'"):
        mjcf.load_model("/nope.xml")
    with pytest.raises(ModelError, match="MuJoCo cannot compile"):
        mjcf.load_model("<mujoco><worldbody><body></mujoco>", is_xml=True)


def test_the_plant_refuses_constraint_forces_at_run_time() -> None:
    """A joint limit that becomes active breaks the data equation: the plant stops with a ModelError."""
    import numpy as np

    from iclsafe.plants import MujocoPlant

    model = mjcf.load_model(BASE.replace('damping="0.8"', 'damping="0.8" range="-0.1 0.1"'), is_xml=True)
    plant = MujocoPlant(model, ["x", "y"])
    plant.reset(np.zeros(2), np.array([1.0, 0.0]))
    with pytest.raises(ModelError, match=r"constraint forces became active at t=\S+ s \(LIMIT_JOINT on joint 'x' "
                                         r"\(range \[-0.1, 0.1\], q = 0.1\d* after the step\)\): .*\(joint_limit_barriers for a joint\'s range"):
        for _ in range(1000):
            plant.step(np.zeros(2))


def test_an_active_constraint_is_named_with_its_joint_or_its_geoms_and_bodies() -> None:
    """What a constraint stop says: the joint at its limit (range and q), the two geoms in contact and their bodies
    (an unnamed geom by its body)."""
    import mujoco

    from iclsafe.plants.mujoco_plant import active_constraints

    xml = """<mujoco><option timestep="0.002"/><compiler angle="radian"/>
    <worldbody><geom name="floor" type="plane" size="1 1 0.1"/>
      <body name="arm" pos="0 0 0.5"><joint name="j" type="hinge" axis="0 1 0" range="-0.3 0.3" limited="true"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 -0.6" size="0.05" mass="1"/></body></worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    data.qpos[0] = 0.5
    mujoco.mj_forward(model, data)
    assert active_constraints(model, data) == [
        "LIMIT_JOINT on joint 'j' (range [-0.3, 0.3], q = 0.5 after the step)",
        "CONTACT between geom 'floor' (body 'world') and geom 1 of body 'arm'",
    ]


def test_every_unsupported_feature_is_reported_in_one_error() -> None:
    """Three features outside the form: one ModelError lists all three, numbered, on one line."""
    text = BASE.replace('integrator="Euler"', 'integrator="RK4"').replace('damping="0.3"', 'damping="0.3" frictionloss="0.1"')
    text = text.replace('gravity="0 0 0"', 'gravity="0 0 0" density="1.2"')
    with pytest.raises(ModelError) as err:
        dynamics_from(text)
    message = str(err.value)
    assert message.startswith("the model has 3 features outside the declared form: (1) integrator RK4")
    assert "(2) joint 'y' has frictionloss 0.1" in message and "(3) fluid forces" in message
    assert "\n" not in message


def test_known_terms_are_carried_not_refused() -> None:
    """Armature, springs, damping on a joint not declared uncertain, fixed-tendon motors: accepted, read as known terms."""
    import numpy as np

    dynamics = EulerLagrangeDynamics(mjcf.load_model(MODELS / "light_arm.xml"), ["shoulder", "elbow"])
    np.testing.assert_allclose(np.diag(dynamics.known.armature), [0.004, 0.003, 0.001])
    np.testing.assert_allclose(dynamics.known.damping, [0.0, 0.0, 0.02])
    assert dynamics.known.implicit_damping
    np.testing.assert_allclose(dynamics.B, [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, -0.3, 0.5]])
    assert dynamics.theta_names == ("mass", "damping_shoulder", "damping_elbow")


def test_mujoco_compile_errors_are_one_line() -> None:
    with pytest.raises(ModelError) as err:
        mjcf.load_model("<mujoco><worldbody><body><geom type='box'/></body></worldbody></mujoco>", is_xml=True)
    assert "\n" not in str(err.value) and "MuJoCo cannot compile" in str(err.value)


def test_force_limits_that_one_actuator_meets_become_input_limits() -> None:
    """MuJoCo clips an actuator's force to its forcerange and the total actuator force on a joint (tendon)
    to its actuatorfrcrange; with one fixed-gain actuator each is exactly a narrower control range."""
    import numpy as np

    text = BASE.replace('damping="0.8"', 'damping="0.8" actuatorfrcrange="-7 5"')
    text = text.replace('<motor name="fx" joint="x" gear="1" ctrlrange="-20 20"/>', '<motor name="fx" joint="x" gear="2" ctrlrange="-20 20"/>')
    text = text.replace('<motor name="fy" joint="y" gear="1" ctrlrange="-20 20"/>', '<motor name="fy" joint="y" gear="1" ctrlrange="-20 20" forcerange="-3 4"/>')
    dynamics = dynamics_from(text)
    np.testing.assert_allclose(dynamics.u_lower, [-3.5, -3.0])
    np.testing.assert_allclose(dynamics.u_upper, [2.5, 4.0])
    # a fixed tendon with one motor: actuatorfrcrange over the motor's gain
    light = (MODELS / "light_arm.xml").read_text()
    tendon = light.split("<fixed name=\"", 1)[1].split("\"", 1)[0]
    light = light.replace(f'<fixed name="{tendon}"', f'<fixed name="{tendon}" actuatorfrcrange="-0.2 0.1"', 1)
    model = mjcf.load_model(light, is_xml=True)
    lo, hi = mjcf.input_limits(model)
    driver = [a for a in range(model.nu) if int(model.actuator_trnid[a, 0]) == 0 and int(model.actuator_trntype[a]) == 3]
    assert len(driver) == 1
    gain = float(model.actuator_gainprm[driver[0], 0])
    assert lo[driver[0]] == max(-0.2 / gain, model.actuator_ctrlrange[driver[0], 0]) and hi[driver[0]] == min(0.1 / gain, model.actuator_ctrlrange[driver[0], 1])


def test_a_folded_joint_force_limit_keeps_the_rows_promise() -> None:
    """A joint actuatorfrcrange narrower than its motor (+-20 N motor, 5 N on the joint), oracle filter,
    a point mass driven at a wall: on every step the filter called feasible, psi after the step is within
    its row's target, and h stays <= 0. (Without the fold the filter counted on braking forces MuJoCo then
    clipped: measured psi' - target up to +1.4e-4 after steps it called feasible, and 0 steps called infeasible.)"""

    from iclsafe.barriers import BarrierSet, HalfPlane, Linear, SitePosition
    from iclsafe.control import ComputedTorque, EllipticSpiral
    from iclsafe.parameters import Box
    from iclsafe.scenarios import EstimatorSettings, ModelSpec, mujoco_scenario

    model = mjcf.load_model(BASE.replace('damping="0.8"', 'damping="0.8" actuatorfrcrange="-5 5"'), is_xml=True)
    wall = BarrierSet([HalfPlane([1.0, 0.0], 0.4, name="wall")], SitePosition("center", "xy"), gamma=Linear(8.0), lift_gain=8.0)
    reference = EllipticSpiral(radii=(0.9, 0.1), omega=1.5, growth=2.0, max_scale=1.0)
    scenario = mujoco_scenario(
        "folded", ModelSpec(model, ["x", "y"], initial_q=[0.0, 0.0]), [wall], ComputedTorque(reference, kp=200.0, kd=30.0),
        Box([1.0, 0.0, 0.0], [3.0, 1.5, 1.5]), mode="oracle", estimator=EstimatorSettings(gain=10.0),
    )
    assert scenario.loop.safety_filter.u_upper[0] == 5.0
    filt = scenario.loop.safety_filter
    seen = []
    call = filt._step

    def spy(*args, **kwargs):  # type: ignore[no-untyped-def]
        result = call(*args, **kwargs)
        seen.append((result.infeasible, result.rows.target.copy(), result.rows.psi.copy(), result.u.copy()))
        return result

    filt._step = spy  # type: ignore[method-assign]
    summary = scenario.run(4.0).summary
    assert summary.status == "completed" and summary.barrier_violation_steps == 0 and summary.max_barrier <= 0.0
    assert max(abs(u[0]) for *_, u in seen) == 5.0  # the filter used the whole (folded) range
    promised = [(target, after) for (infeasible, target, _, _), (_, _, after, _) in zip(seen, seen[1:]) if not infeasible]
    assert len(promised) >= 0.9 * len(seen)
    assert max(float((after - target).max()) for target, after in promised) <= 1e-9


def test_joint_limit_barriers_keep_the_joints_mujoco_margin() -> None:
    """MuJoCo activates a joint limit within the joint's MJCF margin: the barriers keep that much (plus their own) away."""
    from iclsafe.barriers import joint_limit_barriers

    model = mjcf.load_model(BASE.replace('damping="0.8"', 'damping="0.8" range="-0.5 0.5" margin="0.05"'), is_xml=True)
    bset = joint_limit_barriers(model, ["x"], margin=0.1)
    assert [round(b.offset, 12) for b in bset.barriers] == [0.35, 0.35]


def test_joint_limit_barriers_take_one_margin_per_joint() -> None:
    """A margin per joint (a short range beside a long one), in the order of ``joints``; a wrong count, a negative one
    or one too large for its joint's range is one line that names it."""
    from iclsafe import ConfigurationError
    from iclsafe.barriers import joint_limit_barriers

    model = mjcf.load_model(MODELS / "two_link_arm.xml")  # ranges: shoulder [-1.6, 1.6], elbow [-2.6, 2.6]
    bset = joint_limit_barriers(model, ["shoulder", "elbow"], margin=[0.1, 0.5])
    assert [b.name for b in bset.barriers] == ["shoulder_max", "shoulder_min", "elbow_max", "elbow_min"]
    assert [round(b.offset, 12) for b in bset.barriers] == [1.5, 1.5, 2.1, 2.1]
    assert [round(b.offset, 12) for b in joint_limit_barriers(model, ["elbow", "shoulder"], margin=0.2).barriers] == [2.4, 2.4, 1.4, 1.4]
    with pytest.raises(ConfigurationError, match=r"one per joint \(2 for \['shoulder', 'elbow'\]\), got \[0.1\]"):
        joint_limit_barriers(model, ["shoulder", "elbow"], margin=[0.1])
    with pytest.raises(ConfigurationError, match=r"got \[0.1, -0.2\]"):
        joint_limit_barriers(model, ["shoulder", "elbow"], margin=[0.1, -0.2])
    with pytest.raises(ConfigurationError, match=r"margin 2 .* joint 'shoulder'; give that joint a margin below 1.6"):
        joint_limit_barriers(model, ["shoulder", "elbow"], margin=[2.0, 0.1])
    with pytest.raises(ConfigurationError, match=r"joints must be distinct, got \['elbow', 'elbow'\]"):
        joint_limit_barriers(model, ["elbow", "elbow"])


def test_joint_sinusoids_hold_a_joint_of_amplitude_zero_with_any_omega() -> None:
    """A coordinate of amplitude 0 stays at its centre and needs no frequency (omega 0 is taken there); a moving one
    with omega <= 0 is one line naming its index."""
    import numpy as np

    from iclsafe import ConfigurationError
    from iclsafe.control import JointSinusoids

    reference = JointSinusoids([0.1, -0.2, 0.3], amplitude=[1.0, 0.0, 0.5], omega=[2.0, 0.0, 1.0], ramp=1.0)
    p, v, a = reference.sample_many(np.array([0.0, 0.4, 3.0]))
    np.testing.assert_array_equal(p[:, 1], -0.2)
    np.testing.assert_array_equal(v[:, 1], 0.0)
    np.testing.assert_array_equal(a[:, 1], 0.0)
    np.testing.assert_allclose(p[2], [0.1 + np.sin(6.0), -0.2, 0.3 + 0.5 * np.sin(3.0)], rtol=0, atol=1e-15)
    with pytest.raises(ConfigurationError, match=r"omega must be > 0 where the amplitude is not 0, got omega \[2.0, 0.0, -1.0\] \(coordinates \[2\]"):
        JointSinusoids([0.0, 0.0, 0.0], amplitude=[1.0, 0.0, 0.5], omega=[2.0, 0.0, -1.0])


def test_collidable_geoms_are_accepted_and_a_contact_stops_the_run_naming_the_geoms() -> None:
    """Contacts enabled: the point mass (its sphere 1 cm above the floor) runs the steps of the contact-free model
    bit for bit; with the floor raised into the sphere the first step's contact stops the run, naming both geoms."""
    import numpy as np

    from iclsafe.scenarios import point_mass

    touching = BASE.replace('<flag contact="disable"/>', "")
    model = mjcf.load_model(touching, is_xml=True)
    assert mjcf.possible_contacts(model) == [("'floor'", "'mass'")]
    runs = [point_mass(mjcf.load_model(text, is_xml=True), mode="icl").run(1.0, keep_trace=True) for text in (BASE, touching)]
    assert [r.summary.status for r in runs] == ["completed", "completed"]
    for key in ("u", "h", "theta_hat", "q"):
        assert np.array_equal(getattr(runs[0].trace, key), getattr(runs[1].trace, key)), key
    raised = touching.replace('pos="0 0 -0.05"', 'pos="0 0 -0.03"')
    with pytest.raises(ModelError, match=r"^constraint forces became active at t=0\.0010 s \(CONTACT between geom 'floor' "
                                         r"\(body 'world'\) and geom 'mass' \(body 'mass'\)\): .* a keep-out capsule for a contact"):
        point_mass(mjcf.load_model(raised, is_xml=True), mode="icl").run(1.0)


@pytest.mark.parametrize("edit", [
    lambda t: t.replace('damping="0.8"', 'damping="0.8" range="-1 1"').replace('gear="1" ctrlrange="-20 20"/>', 'gear="1" ctrlrange="-1 1"/>', 1),
    lambda t: t.replace('damping="0.8"', 'damping="0.8" range="-0.45 0.5"').replace(
        'gear="1" ctrlrange="-20 20"/>', 'gear="40" ctrlrange="-0.45 0.5"/>', 1),
], ids=["whole-number range", "geared"])
def test_a_motor_limit_that_only_looks_like_its_joints_range_is_accepted(edit) -> None:  # type: ignore[no-untyped-def]
    """Whole numbers (``-1 1``) may well be a torque limit, and a geared motor's ctrlrange is not in joint units: only
    a gear-1 motor whose ctrlrange is its joint's range to round-off, in other than whole numbers, is refused."""
    dyn = dynamics_from(edit(BASE))
    assert dyn.u_lower[0] < 0.0 < dyn.u_upper[0]


def test_possible_contacts_follow_the_pairs_and_excludes_of_the_mjcf() -> None:
    touching = BASE.replace('<flag contact="disable"/>', "")
    assert mjcf.possible_contacts(mjcf.load_model(touching, is_xml=True)) == [("'floor'", "'mass'")]
    excluded = touching.replace("</worldbody>", '</worldbody><contact><exclude body1="world" body2="mass"/></contact>')
    assert mjcf.possible_contacts(mjcf.load_model(excluded, is_xml=True)) == []
    paired = BASE.replace("</worldbody>", '</worldbody><contact><pair geom1="floor" geom2="mass"/></contact>')
    assert mjcf.possible_contacts(mjcf.load_model(paired, is_xml=True)) == []  # (contacts disabled: none can touch)
    paired_on = paired.replace('<flag contact="disable"/>', "").replace('<geom name="mass"', '<geom name="mass" contype="0" conaffinity="0"')
    assert mjcf.possible_contacts(mjcf.load_model(paired_on, is_xml=True)) == [("'floor'", "'mass'")]  # (the explicit pair)
