"""Inertial parameters of a body and their regressor (iclsafe/dynamics/body_inertia.py), checked against MuJoCo's
own inverse dynamics (mj_rne) with random parameters: mj_rne is linear in each body's ten parameters, so the
difference of two mj_rne calls with two parameter sets must equal Y times their difference."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from iclsafe import ConfigurationError, ModelError
from iclsafe.dynamics.body_inertia import OPTIONS, BodyRegressor, body_parameters, inertia_matrix, set_body_parameters
from iclsafe.scenarios import PANDA_MODEL
from models import panda_with_motors

pytestmark = pytest.mark.xdist_group("payload")  # (one worker compiles the body kernels the payload arm's use: README, the test command)

BODIES = ("link7", "link4")


def random_parameters(rng: np.random.Generator) -> np.ndarray:
    """A physically consistent pi: mass 0.1-3 kg, centre of mass in a 10 cm box, principal moments obeying the
    triangle inequalities, in a random frame."""
    m = float(rng.uniform(0.1, 3.0))
    c = rng.uniform(-0.1, 0.1, size=3)
    a, b = rng.uniform(0.001, 0.05, size=2)
    moments = np.array([a, b, float(rng.uniform(abs(a - b), a + b))])
    axes, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    about_com = axes @ np.diag(moments) @ axes.T
    inertia = about_com + m * (float(c @ c) * np.eye(3) - np.outer(c, c))
    return np.array([m, *(m * c), inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2], inertia[1, 2]])


def rne(model: mujoco.MjModel, data: mujoco.MjData, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    data.qpos[:], data.qvel[:], data.qacc[:] = q, v, a
    mujoco.mj_fwdPosition(model, data)
    mujoco.mj_fwdVelocity(model, data)
    out = np.zeros(model.nv)
    mujoco.mj_rne(model, data, 1, out)
    return out


def random_state(model: mujoco.MjModel, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lo, hi = model.jnt_range[:, 0], model.jnt_range[:, 1]
    return rng.uniform(lo, hi), rng.normal(scale=2.0, size=model.nv), rng.normal(scale=10.0, size=model.nv)


def test_parameters_read_and_written_back_are_the_same_and_inconsistent_ones_are_refused() -> None:
    model = mujoco.MjModel.from_xml_path(str(PANDA_MODEL))
    rng = np.random.default_rng(0)
    for body in BODIES:
        pi = random_parameters(rng)
        set_body_parameters(model, body, pi)
        np.testing.assert_allclose(body_parameters(model, body), pi, rtol=1e-12, atol=1e-15)
    pi = body_parameters(model, "link7")
    bad = pi.copy()
    bad[4:7] = [1.0, 0.1, 0.1]  # Ixx > Iyy + Izz about the centre of mass
    with pytest.raises(ConfigurationError, match="not physically consistent.*principal moments"):
        set_body_parameters(model, "link7", bad)
    with pytest.raises(ConfigurationError, match="mass must be > 0, got -1.0"):
        set_body_parameters(model, "link7", np.array([-1.0, *pi[1:]]))
    with pytest.raises(ModelError, match="body 'hand' is not a body of the model.*link7"):
        body_parameters(model, "hand")
    with pytest.raises(ConfigurationError, match="option 'inertia' is not one of \\['mass', 'mass\\+com', 'full'\\]"):
        BodyRegressor(model, {"link7": "inertia"})


@pytest.mark.parametrize("option", list(OPTIONS))
def test_the_regressor_times_the_parameters_is_mujocos_inverse_dynamics(option: str) -> None:
    """On 1000 random states and parameter pairs per option: mj_rne(pi_2) - mj_rne(pi_1) = Y (theta_2 - theta_1)
    to 1e-10 of the torques, for two bodies at once (the last link and one in the middle)."""
    model = mujoco.MjModel.from_xml_path(str(PANDA_MODEL))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(1)
    for body in BODIES:
        set_body_parameters(model, body, random_parameters(rng))
    regressor = BodyRegressor(model, {body: option for body in BODIES})
    assert regressor.dim == len(BODIES) * OPTIONS[option] and regressor.names[0].startswith("link7.m")
    reference = {body: body_parameters(model, body) for body in BODIES}

    def draw() -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """theta and the full pi of each body for the option (the fixed part from the reference)."""
        theta, full = [], {}
        for body in BODIES:
            pi0 = reference[body]
            if option == "full":
                pi = random_parameters(rng)
                theta += list(pi)
            elif option == "mass+com":  # (m, h) moved a little, I_o kept: still consistent
                pi = pi0.copy()
                pi[0] *= float(rng.uniform(0.8, 1.2))
                pi[1:4] += rng.uniform(-0.002, 0.002, size=3)
                theta += list(pi[:4])
            else:
                s = float(rng.uniform(0.2, 3.0))
                pi = s * pi0 / pi0[0]
                theta.append(s)
            full[body] = pi
        return np.array(theta), full

    worst = 0.0
    for _ in range(1000):
        q, v, a = random_state(model, rng)
        (theta_1, pi_1), (theta_2, pi_2) = draw(), draw()
        taus = []
        for pis in (pi_1, pi_2):
            for body in BODIES:
                set_body_parameters(model, body, pis[body])
            taus.append(rne(model, data, q, v, a))
        for body in BODIES:  # the regressor is built on the reference parameters (it does not depend on them)
            set_body_parameters(model, body, reference[body])
        rne(model, data, q, v, a)
        Y, known = regressor.evaluate(model, data, a)
        assert Y.shape == (model.nv, regressor.dim)
        predicted = Y @ (theta_2 - theta_1)
        scale = max(float(np.abs(taus[0]).max()), float(np.abs(taus[1]).max()))
        worst = max(worst, float(np.abs(taus[1] - taus[0] - predicted).max()) / scale)
    print(f"{option}: worst relative difference {worst:.2e}")
    assert worst <= 1e-10, worst


def test_one_bodys_regressor_is_its_share_of_the_inverse_dynamics() -> None:
    """Y_b pi_b + the rest = mj_rne, where the rest is mj_rne with the body's mass made negligible (1e-12 of it)."""
    model = mujoco.MjModel.from_xml_path(str(PANDA_MODEL))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(2)
    regressor = BodyRegressor(model, {"link7": "full"})
    pi = body_parameters(model, "link7")
    for _ in range(20):
        q, v, a = random_state(model, rng)
        total = rne(model, data, q, v, a)
        Y, _ = regressor.evaluate(model, data, a)
        set_body_parameters(model, "link7", 1e-12 * pi)
        rest = rne(model, data, q, v, a)
        set_body_parameters(model, "link7", pi)
        np.testing.assert_allclose(Y @ pi + rest, total, rtol=0, atol=1e-10 * float(np.abs(total).max()))
    assert float(np.abs(inertia_matrix(pi) - inertia_matrix(pi).T).max()) == 0.0


def test_the_regressor_makes_mujocos_euler_step_exact_icl_data() -> None:
    """The ICL data equation with the body regressor against MuJoCo's own integrator: after one Euler step (implicit
    damping, armature) from random states under random inputs, every body's Y_b(q, v, a) pi_b summed, with
    a = (v' - v) / dt, equals the step's forces less armature and implicit damping:
    sum_b Y_b pi_b = qfrc_actuator + qfrc_passive + qfrc_constraint - (A + dt D) a, to round-off (the arm with
    torque motors and Euler: the servos' implicit velocity gains are the form's, tests/test_servos.py)."""
    model = panda_with_motors()
    data = mujoco.MjData(model)
    rng = np.random.default_rng(3)
    bodies = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, model.nbody)]
    regressor = BodyRegressor(model, {body: "full" for body in bodies})
    pi = np.concatenate([body_parameters(model, body) for body in bodies])
    dt = model.opt.timestep
    implicit = np.diag(model.dof_armature + dt * model.dof_damping)
    worst = 0.0
    for _ in range(200):
        q, v, _ = random_state(model, rng)
        data.qpos[:], data.qvel[:] = q, v
        data.ctrl[:] = rng.uniform(model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1])
        mujoco.mj_step(model, data)  # (the force fields are those of the state the step started from)
        a = (np.array(data.qvel) - v) / dt
        forces = data.qfrc_actuator + data.qfrc_passive + data.qfrc_constraint - implicit @ a
        data.qpos[:], data.qvel[:] = q, v
        mujoco.mj_fwdPosition(model, data)
        mujoco.mj_fwdVelocity(model, data)
        Y, _ = regressor.evaluate(model, data, a)
        worst = max(worst, float(np.abs(Y @ pi - forces).max()) / float(np.abs(forces).max()))
    print(f"Euler step: worst relative difference {worst:.2e}")
    assert worst <= 1e-10, worst


def test_the_mass_option_on_a_body_of_zero_mass_is_refused_in_one_line() -> None:
    """``"mass"`` scales the model's own parameters by ``m / m_0``: a body the model gives no mass (a welded frame)
    has nothing to scale, and the regressor is refused when it is made, naming the body and what to do."""
    xml = """<mujoco><worldbody><body name="arm"><joint name="j" axis="0 1 0"/><geom size="0.1" mass="1"/>
             <body name="frame" pos="0 0 0.2"/></body></worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    with pytest.raises(ConfigurationError, match=r"uncertain body 'frame': option 'mass' scales .* its mass is 0\.0; .*'full'") as error:
        BodyRegressor(model, {"frame": "mass"})
    assert "\n" not in str(error.value)
    assert BodyRegressor(model, {"frame": "full"}).dim == 10  # (the other options need no scale)


def test_a_pickled_rigid_body_model_updates_its_own_data() -> None:
    """The rigid-body form's update runs on handles of its nominal data packed once: a copy and an unpickled model
    pack their own (the packed handles are not part of the state), and give the original's terms at the same state."""
    import copy
    import pickle

    from iclsafe.dynamics import RigidBodyDynamics

    model = panda_with_motors()
    dynamics = RigidBodyDynamics(model, {"link7": "full"}, ("joint1", "joint4"))
    rng = np.random.default_rng(4)
    q, v = rng.uniform(-0.5, 0.5, model.nq), rng.uniform(-1.0, 1.0, model.nv)
    dynamics.update(q, v, 0.0)
    for other in (pickle.loads(pickle.dumps(dynamics)), copy.deepcopy(dynamics)):
        assert other._update_args is None or other._update_args.data != dynamics._update_args.data
        other.update(q + 0.1, v, 0.0)  # (moves only the copy)
        dynamics.update(q, v, 0.0)
        M_f, M_theta, f_0 = dynamics.M_f.copy(), dynamics.M_theta.copy(), dynamics.f_0.copy()
        other.update(q, v, 0.0)
        assert other.data is not dynamics.data and other._update_args.data != dynamics._update_args.data
        np.testing.assert_array_equal(other.M_f, M_f)
        np.testing.assert_array_equal(other.M_theta, M_theta)
        np.testing.assert_array_equal(other.f_0, f_0)
        np.testing.assert_array_equal(dynamics.M_f, M_f)  # (the original's own data was not written by the copy)
