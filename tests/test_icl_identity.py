"""The ICL data equation holds to round-off in discrete time (iclsafe/dynamics/euler_lagrange.py derives it)."""

from __future__ import annotations

import re

import mujoco
import numpy as np
import pytest
from models import POINT_MASS_3D, TWO_LINK

from conftest import MODELS
from iclsafe import mjcf
from iclsafe.dynamics import EulerLagrangeDynamics
from iclsafe.plants import MujocoPlant

# The light arm without its joint ranges (random states would hit them).
LIGHT_ARM = re.sub(r' range="[^"]*"', "", (MODELS / "light_arm.xml").read_text())

CASES = [
    ("point_mass", (MODELS / "point_mass.xml").read_text(), ["x", "y"]),
    ("point_mass_3d_gravity", POINT_MASS_3D, ["x", "y", "z"]),
    ("two_link_gravity", TWO_LINK, ["shoulder", "elbow"]),
    # armature, fixed-tendon motors, a spring and known damping, 20 ms; and the same with explicit damping
    ("light_arm_20ms", LIGHT_ARM, ["shoulder", "elbow"]),
    ("light_arm_20ms_explicit", LIGHT_ARM.replace('<flag contact="disable"/>', '<flag contact="disable" eulerdamp="disable"/>'),
     ["shoulder", "elbow"]),
]


def random_step(plant: MujocoPlant, dynamics: EulerLagrangeDynamics, rng: np.random.Generator):  # type: ignore[no-untyped-def]
    """One plant step from a random state with a random input: ``(q, v, q1, v1, Y, z)``."""
    q = rng.uniform(-1.5, 1.5, plant.model.nq)
    v = rng.uniform(-3.0, 3.0, plant.model.nv)
    u = rng.uniform(dynamics.u_lower, dynamics.u_upper)
    plant.reset(q, v)
    dynamics.update(q, v, 0.0)
    applied = plant.step(u)
    q1, v1 = plant.state()
    Y, z = dynamics.icl_increment(applied, q1, v1)
    return q, v, q1, v1, Y, z


@pytest.mark.parametrize(("name", "xml", "joints"), CASES, ids=[c[0] for c in CASES])
def test_one_step_identity_residual(name: str, xml: str, joints: list[str]) -> None:
    """z_k - Y_k theta_true <= 1e-9 for random states and inputs, on models with and without gravity."""
    model = mjcf.load_model(xml, is_xml=True)
    plant = MujocoPlant(model, joints)
    dynamics = EulerLagrangeDynamics(model, joints)
    theta = plant.true_theta()
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(300):
        *_, Y, z = random_step(plant, dynamics, rng)
        worst = max(worst, float(np.max(np.abs(Y @ theta - z))))
    assert worst <= 1e-9, f"{name}: residual {worst:.3e}"
    assert worst > 0.0 or name == "point_mass"  # the comparison is real, not vacuous


@pytest.mark.parametrize(("name", "xml", "joints"), CASES, ids=[c[0] for c in CASES])
def test_identity_matches_mujoco_discrete_inverse(name: str, xml: str, joints: list[str]) -> None:
    """Y_k theta / h equals MuJoCo's own discrete inverse dynamics (mj_inverse + invdiscrete) on the truth.

    Two implementations of the same identity: ours from the nominal model and theta,
    MuJoCo's from the true model.
    """
    model = mjcf.load_model(xml, is_xml=True)
    plant = MujocoPlant(model, joints)
    dynamics = EulerLagrangeDynamics(model, joints)
    theta = plant.true_theta()
    inverse_model = mjcf.load_model(xml, is_xml=True)
    inverse_model.opt.enableflags |= int(mujoco.mjtEnableBit.mjENBL_INVDISCRETE)
    inverse_data = mujoco.MjData(inverse_model)
    rng = np.random.default_rng(1)
    h = model.opt.timestep
    for _ in range(50):
        q, v, _, v1, Y, _ = random_step(plant, dynamics, rng)
        inverse_data.qpos[:] = q
        inverse_data.qvel[:] = v
        inverse_data.qacc[:] = (v1 - v) / h
        mujoco.mj_inverse(inverse_model, inverse_data)
        # MuJoCo's inverse holds the known terms too: Y theta / h + (A + I h D_known) a - f = qfrc_inverse.
        dynamics.update(q, v, 0.0)
        known = dynamics.fixed_inertia @ ((v1 - v) / h) - dynamics.f_known
        np.testing.assert_allclose(Y @ theta / h + known, inverse_data.qfrc_inverse, rtol=1e-8, atol=1e-8)


@pytest.mark.parametrize(("name", "xml", "joints"), CASES, ids=[c[0] for c in CASES])
def test_the_inverse_dynamics_input_realises_the_command_in_mujocos_step(name: str, xml: str, joints: list[str]) -> None:
    """``u = inverse_dynamics(a, theta_true)`` applied to MuJoCo's step from the same state gives ``(v1 - v) / h = a``
    (the controller's model checked against MuJoCo's own step, not against another transcription of it).

    Commands whose input the plant's limits would clip are drawn again; at least 40 of 50 are kept."""
    model = mjcf.load_model(xml, is_xml=True)
    plant = MujocoPlant(model, joints)
    dynamics = EulerLagrangeDynamics(model, joints)
    theta = plant.true_theta()
    rng = np.random.default_rng(2)
    h = model.opt.timestep
    kept, worst = 0, 0.0
    for _ in range(50):
        q = rng.uniform(-1.5, 1.5, model.nq)
        v = rng.uniform(-3.0, 3.0, model.nv)
        plant.reset(q, v)
        dynamics.update(q, v, 0.0)
        command = rng.uniform(-5.0, 5.0, model.nv)
        u = dynamics.inverse_dynamics(command, theta)
        for _ in range(20):  # (a smaller command where the input would leave the limits)
            if np.all((u >= dynamics.u_lower) & (u <= dynamics.u_upper)):
                break
            command *= 0.5
            u = dynamics.inverse_dynamics(command, theta)
        else:
            continue
        applied = plant.step(u)
        assert np.array_equal(applied, u)
        realised = (plant.state()[1] - v) / h
        worst = max(worst, float(np.max(np.abs(realised - command))) / (1.0 + float(np.max(np.abs(command)))))
        kept += 1
    assert kept >= 40, f"{name}: only {kept} commands within the input limits"
    assert worst <= 1e-9, f"{name}: realised acceleration off by {worst:.3e} (relative)"
