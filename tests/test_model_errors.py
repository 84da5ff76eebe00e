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
        (lambda t: t.replace('<flag contact="disable"/>', ""), ("x", "y"), "geoms 'floor' and 'mass' can collide"),
        (lambda t: t.replace('damping="0.3"', 'damping="0.3" frictionloss="0.1"'), ("x", "y"), "joint 'y' has frictionloss 0.1"),
        (lambda t: t.replace('damping="0.3"', 'damping="0.3" stiffness="2" springyield="1"'), ("x", "y"), "yielding or plastic spring"),
        (lambda t: t.replace('<motor name="fx" joint="x" gear="1"', '<motor name="fx" site="center" gear="1 0 0 0 0 0"'), ("x", "y"),
         "actuator 'fx' has a site transmission"),
        (lambda t: t.replace('gravity="0 0 0"', 'gravity="0 0 0" density="1.2"'), ("x", "y"), "fluid forces"),
        (lambda t: t, ("x", "z"), "declared uncertain joint 'z' does not exist in the model; its joints are ['x', 'y']"),
        (lambda t: t, ("x", "x", "y"), "uncertain joint 'x' is declared twice"),
        (lambda t: t.replace('<motor name="fy" joint="y" gear="1" ctrlrange="-20 20"/>', ""), ("x", "y"),
         "uncertain joint 'y' has no actuator acting on it"),
        (lambda t: t.replace('ctrlrange="-20 20"/>', 'ctrlrange="-20 20" forcerange="-5 5"/>', 1), ("x", "y"),
         "actuator 'fx' is forcelimited"),
        (lambda t: t.replace("</worldbody>", '</worldbody><equality><joint joint1="x" joint2="y"/></equality>'), ("x", "y"),
         "equality constraint"),
        (lambda t: t.replace('<motor name="fx" joint="x" gear="1"', '<position name="fx" joint="x" kp="10"'), ("x", "y"),
         "actuator 'fx' has a non-fixed gain or a bias"),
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
    with pytest.raises(ModelError, match="constraint forces became active"):
        for _ in range(1000):
            plant.step(np.zeros(2))


def test_every_unsupported_feature_is_reported_in_one_error() -> None:
    """Three features outside the form: one ModelError lists all three, numbered, on one line."""
    text = BASE.replace('integrator="Euler"', 'integrator="RK4"').replace('damping="0.3"', 'damping="0.3" frictionloss="0.1"')
    text = text.replace('ctrlrange="-20 20"/>', 'ctrlrange="-20 20" forcerange="-5 5"/>', 1)
    with pytest.raises(ModelError) as err:
        dynamics_from(text)
    message = str(err.value)
    assert message.startswith("the model has 3 features outside the declared form: (1) integrator RK4")
    assert "(2) joint 'y' has frictionloss 0.1" in message and "(3) actuator 'fx' is forcelimited" in message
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
