"""The rigid-body form (iclsafe/dynamics/rigid_body.py, rigid_body_rows.py): unknown inertial parameters of a declared
body and unknown joint dampings on the 7-joint arm, checked against MuJoCo itself, twice: on the arm with torque
motors and Euler (``models.panda_with_motors``), and on the arm as shipped (position servos with force limits,
implicitfast), its contacts disabled (at random poses its geoms touch) and its targets drawn in each state's input box.

- its affine decomposition M_e(theta) = M_f + sum_j theta_j M_j, C theta is MuJoCo's mass matrix and bias;
- its ICL data are exact for MuJoCo's Euler step (implicit damping, armature) with a payload in the hand;
- its rows hold for MuJoCo's true next step, for payloads and dampings drawn in Theta, at wide and narrow
  parameter sets, and are MuJoCo's step itself (no remainder) for known parameters.
"""

from __future__ import annotations

import copy
import itertools

import mujoco
import numpy as np
import pytest

from iclsafe import ConfigurationError, mjcf
from iclsafe.barriers import BarrierSet, HalfPlane, KeepOutDisk, Linear, SitePosition, joint_limit_barriers
from iclsafe.dynamics import BodyRegressor, BoundContext, PayloadSet, RigidBodyDynamics, body_parameters, payload_box, set_body_parameters
from iclsafe.dynamics.body_inertia import OPTIONS
from iclsafe.dynamics.rigid_body_rows import RigidBodyStepRows
from iclsafe.dynamics.vertex_rows import VertexStepRows
from iclsafe.plants import MujocoPlant
from iclsafe.scenarios import PANDA_MODEL
from models import panda_with_motors

pytestmark = pytest.mark.xdist_group("payload")  # (one worker compiles the payload arm's kernels: README, the test command)

UNCERTAIN_JOINTS = ("joint1", "joint2", "joint4")
COM_LOWER, COM_UPPER = (-0.05, -0.05, 0.08), (0.05, 0.05, 0.18)


def payload(rng: np.random.Generator) -> np.ndarray:
    """A consistent payload for link7: 0-3 kg, centre of mass in the box, principal moments up to 2.5e-3."""
    m = float(rng.uniform(0.0, 3.0))
    c = rng.uniform(COM_LOWER, COM_UPPER)
    about_origin = np.diag(rng.uniform(0.0, 0.0025, size=3)) + m * (float(c @ c) * np.eye(3) - np.outer(c, c))
    return np.array([m, *(m * c), *(about_origin[i, j] for i, j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)))])


@pytest.fixture(scope="module", params=["motors", "servos"])
def arm(request: pytest.FixtureRequest) -> mujoco.MjModel:
    if request.param == "motors":
        return panda_with_motors()
    model = mujoco.MjModel.from_xml_path(str(PANDA_MODEL))
    model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    return model


def random_state(model: mujoco.MjModel, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """A pose 0.1 rad inside the joint ranges and a velocity ~N(0, 1); with servos the velocity is clipped so that each
    servo can still apply a force inside its forcerange (its target ``q + kv v / kp`` inside the ctrlrange)."""
    lo, hi = model.jnt_range[:, 0], model.jnt_range[:, 1]
    q, v = rng.uniform(lo + 0.1, hi - 0.1), rng.normal(scale=1.0, size=model.nv)
    if mjcf.has_servos(model):
        lead = -model.actuator_biasprm[:, 2] / model.actuator_gainprm[:, 0]  # kv / kp [s], one servo per joint here
        v = np.clip(v, (lo + 0.05 - q) / lead, (hi - 0.05 - q) / lead)
    return q, v


def random_input(dynamics: RigidBodyDynamics, rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    """An input drawn in the box at the dynamics' last update (the state's, with force-limited servos), shrunk about
    its centre by ``scale``."""
    box = dynamics.input_box()
    lo, hi = box if box is not None else (dynamics.u_lower, dynamics.u_upper)
    mid, half = (lo + hi) / 2, scale * (hi - lo) / 2
    return rng.uniform(mid - half, mid + half)


@pytest.mark.parametrize("option", list(OPTIONS))
def test_the_decomposition_is_mujocos_mass_matrix_and_bias(arm: mujoco.MjModel, option: str) -> None:
    """sum_j theta_j M_j + M_known = mj_fullM less armature, C theta + c_known = qfrc_bias, every body declared."""
    model = copy.deepcopy(arm)
    data = mujoco.MjData(model)
    bodies = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, model.nbody)]
    regressor = BodyRegressor(model, {b: option for b in bodies})
    theta = np.concatenate([body_parameters(model, b)[: OPTIONS[option]] for b in bodies])
    rng = np.random.default_rng(0)
    for _ in range(20):
        data.qpos[:], data.qvel[:] = random_state(model, rng)
        mujoco.mj_fwdPosition(model, data)
        mujoco.mj_fwdVelocity(model, data)
        M_theta, C_theta, M_known, c_known = regressor.inertia_terms(model, data)
        M = np.zeros((model.nv, model.nv))
        mujoco.mj_fullM(model, data, M)
        M -= np.diag(model.dof_armature)
        np.testing.assert_allclose(np.tensordot(theta, M_theta, axes=1) + M_known, M, rtol=0, atol=1e-13 * np.abs(M).max())
        np.testing.assert_allclose(C_theta @ theta + c_known, data.qfrc_bias, rtol=0, atol=1e-13 * np.abs(data.qfrc_bias).max())


def test_icl_data_are_exact_for_mujocos_step_with_a_payload(arm: mujoco.MjModel) -> None:
    """Y_k theta = z_k for one MuJoCo step (implicit damping, armature) from random states under random inputs, with
    a random payload and dampings in the truth, to round-off of z."""
    rng = np.random.default_rng(1)
    truth = copy.deepcopy(arm)
    own = body_parameters(truth, "link7")
    dynamics = RigidBodyDynamics(arm, {"link7": "full"}, UNCERTAIN_JOINTS)
    assert dynamics.theta_names[:3] == ("link7.m", "link7.mcx", "link7.mcy") and dynamics.theta_names[-1] == "damping_joint4"
    plant = MujocoPlant(truth, UNCERTAIN_JOINTS, {"link7": "full"})
    worst = 0.0
    for _ in range(100):
        theta = np.concatenate([own + payload(rng), rng.uniform(0.0, 2.0, size=3)])
        plant.set_true_parameters(list(enumerate(theta)))
        np.testing.assert_allclose(plant.true_theta(), theta, rtol=1e-12, atol=1e-15)
        q, v = random_state(arm, rng)
        plant.reset(q, v)
        plant.set_true_parameters(list(enumerate(theta)))  # (reset restores the model as given)
        dynamics.update(q, v, 0.0)
        u = plant.step(random_input(dynamics, rng))
        q1, v1 = plant.state()
        Y, z = dynamics.icl_increment(u, q1, v1)
        worst = max(worst, float(np.abs(Y @ theta - z).max()) / float(np.abs(z).max()))
    print(f"worst relative ICL residual {worst:.2e}")
    assert worst <= 1e-10


def test_a_reset_plant_is_the_model_as_given(arm: mujoco.MjModel) -> None:
    plant = MujocoPlant(copy.deepcopy(arm), UNCERTAIN_JOINTS, {"link7": "full"})
    before = plant.true_theta()
    pi = before.copy()
    pi[:10] += payload(np.random.default_rng(2))
    plant.set_true_parameters(list(enumerate(pi)))
    assert plant.true_theta()[0] > before[0]
    plant.reset(np.zeros(7), np.zeros(7))
    np.testing.assert_allclose(plant.true_theta(), before, rtol=1e-12, atol=1e-15)
    bad = before.copy()
    bad[4] = 10.0  # I_xx far above I_yy + I_zz
    with pytest.raises(ConfigurationError, match="not physically consistent"):
        plant.set_true_parameters([(4, 10.0)])


def test_payload_box_holds_every_consistent_payload(arm: mujoco.MjModel) -> None:
    lower, upper = payload_box(arm, "link7", (0.0, 3.0), COM_LOWER, COM_UPPER, max_moment=0.005)
    own = body_parameters(arm, "link7")
    rng = np.random.default_rng(3)
    for _ in range(2000):
        pi = own + payload(rng)
        assert (pi >= lower - 1e-15).all() and (pi <= upper + 1e-15).all()
    np.testing.assert_allclose(lower[0], own[0])
    with pytest.raises(ConfigurationError, match=r"payload mass range \(2.0, 1.0\) must be 0 <= lo <= hi"):
        payload_box(arm, "link7", (2.0, 1.0), COM_LOWER, COM_UPPER)


def _payload_arm(arm: mujoco.MjModel, *, with_payload_set: bool = False):  # type: ignore[no-untyped-def]
    """``(lo, hi, own, dynamics, builder, truth, data)``: Theta's box (a 0-3 kg payload of link7 in the centre-of-mass
    box, moments up to 5e-3, dampings in [0, 2]), link7's own parameters, the payload form with its floor (and its
    PayloadSet), the rows of the table, a sphere and every joint limit, and a truth model to step."""
    lo_b, hi_b = payload_box(arm, "link7", (0.0, 3.0), COM_LOWER, COM_UPPER, max_moment=0.005)
    lo, hi = np.concatenate([lo_b, np.zeros(3)]), np.concatenate([hi_b, np.full(3, 2.0)])
    own = body_parameters(arm, "link7")
    payloads = PayloadSet("link7", own, (0.0, 3.0), COM_LOWER, COM_UPPER, 0.005) if with_payload_set else None
    dynamics = RigidBodyDynamics(arm, {"link7": "full"}, UNCERTAIN_JOINTS, inertia_floor=np.concatenate([own, np.zeros(3)]),
                                 payload=payloads)
    sets = [
        BarrierSet([HalfPlane([0.0, 0.0, -1.0], -0.2, name="table"), KeepOutDisk((0.45, 0.35, 0.45), 0.12, name="sphere")],
                   SitePosition("hand", "xyz"), gamma=Linear(5.0), lift_gain=5.0),
        joint_limit_barriers(arm, tuple(f"joint{i}" for i in range(1, 8)), margin=0.05, gamma=Linear(5.0), lift_gain=5.0),
    ]
    truth = copy.deepcopy(arm)
    return lo, hi, own, dynamics, dynamics.bind(sets), truth, mujoco.MjData(truth)


def _rows_and_truth(arm: mujoco.MjModel, spread: float, seed: int, trials: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(bound - (psi_true - target), remainder)`` per trial: the row at the applied input with the true theta, less
    what MuJoCo's true step gives (must be >= 0), for random states, inputs, truths and contexts whose deviations are
    ``spread`` of Theta's half-widths (at least the distance to the truth)."""
    rng = np.random.default_rng(seed)
    lo, hi, own, dynamics, builder, truth, data = _payload_arm(arm)
    out = []
    while len(out) < trials:
        theta = np.concatenate([own + payload(rng), rng.uniform(0.0, 2.0, size=3)])
        set_body_parameters(truth, "link7", theta[:10])
        truth.dof_damping[[0, 1, 3]] = theta[10:]
        mujoco.mj_setConst(truth, data)
        ref = np.clip(theta + spread * rng.uniform(-0.5, 0.5, theta.size) * (hi - lo), lo, hi)
        deviation = np.maximum(np.abs(theta - ref), spread * (hi - lo) / 2)
        q, v = random_state(arm, rng)
        dynamics.update(q, v, 0.0)
        u = random_input(dynamics, rng)
        rows = builder.prepare(BoundContext(ref, deviation, float(np.linalg.norm(deviation)), ref - deviation)).at(u)
        data.qpos[:], data.qvel[:], data.ctrl[:] = q, v, u
        data.time = 0.0
        mujoco.mj_step(truth, data)
        if data.nefc:
            continue
        dynamics.update(np.array(data.qpos), np.array(data.qvel), 0.0)
        h_next = builder.prepare(BoundContext(ref, 0.0 * deviation, 0.0, ref)).h
        psi_true = ((1.0 + builder._lift * dynamics.dt) * h_next - rows.h) / dynamics.dt
        out.append((rows.a @ u + rows.phi @ theta + rows.c - (psi_true - rows.target), rows.remainder))
    return out


@pytest.mark.parametrize("spread", [1.0, 0.1, 1e-3])
def test_rows_hold_for_mujocos_true_step(arm: mujoco.MjModel, spread: float) -> None:
    """Every row, at the input it was built for and the true parameters, is at least psi' - target of MuJoCo's
    true step: 200 random states, inputs, payloads and dampings per spread of the allowed parameters."""
    results = _rows_and_truth(arm, spread, seed=int(spread * 1000) + 4, trials=200)
    slack = np.concatenate([s for s, _ in results])
    remainder = np.concatenate([r for _, r in results])
    print(f"spread {spread}: min slack {slack.min():.3e}, median remainder {np.median(remainder):.3e}")
    assert slack.min() >= -1e-9
    assert np.isfinite(remainder).all() and (remainder >= 0.0).all()


def test_the_remainder_vanishes_quadratically_as_the_allowed_set_shrinks(arm: mujoco.MjModel) -> None:
    """So icl tends to oracle: a hundredth of the spread gives at most a thousandth of the median remainder."""
    wide, narrow = (float(np.median(np.concatenate([r for _, r in _rows_and_truth(arm, s, seed=6, trials=50)]))) for s in (0.1, 1e-3))
    print(f"median remainder {wide:.3e} -> {narrow:.3e}")
    assert 0.0 < narrow <= 1e-3 * wide


def test_with_known_parameters_the_row_is_mujocos_step(arm: mujoco.MjModel) -> None:
    """Deviation 0 (oracle): no remainder, and the row at the truth equals psi' - target of the true step to round-off."""
    rng = np.random.default_rng(5)
    own = body_parameters(arm, "link7")
    truth = copy.deepcopy(arm)
    theta = np.concatenate([own + payload(rng), [0.5, 1.0, 1.5]])
    set_body_parameters(truth, "link7", theta[:10])
    truth.dof_damping[[0, 1, 3]] = theta[10:]
    data = mujoco.MjData(truth)
    dynamics = RigidBodyDynamics(arm, {"link7": "full"}, UNCERTAIN_JOINTS)
    builder = dynamics.bind([joint_limit_barriers(arm, tuple(f"joint{i}" for i in range(1, 8)), margin=0.05)])
    known = BoundContext(theta, np.zeros(theta.size), 0.0, theta)
    for _ in range(50):
        q, v = random_state(arm, rng)
        dynamics.update(q, v, 0.0)
        u = random_input(dynamics, rng)
        rows = builder.prepare(known).at(u)
        assert (rows.remainder == 0.0).all()
        data.qpos[:], data.qvel[:], data.ctrl[:] = q, v, u
        mujoco.mj_step(truth, data)
        dynamics.update(np.array(data.qpos), np.array(data.qvel), 0.0)
        h_next = builder.prepare(known).h
        psi_true = ((1.0 + builder._lift * dynamics.dt) * h_next - rows.h) / dynamics.dt
        np.testing.assert_allclose(rows.a @ u + rows.phi @ theta + rows.c, psi_true - rows.target, rtol=0, atol=1e-9)


@pytest.mark.parametrize("p", [1, 3, 10, 13])
def test_box_norm_max_is_the_largest_vertex_per_group(p: int) -> None:
    """The compiled Gray-code walk against every vertex enumerated (groups of 10 added, as documented)."""
    import itertools

    from iclsafe.dynamics.rigid_body_rows import box_norm_max

    rng = np.random.default_rng(p)
    Z, d = rng.normal(size=(2, 3, 7, p)), rng.uniform(0.0, 1.0, p)

    def brute(z: np.ndarray) -> float:
        return sum(
            max(float(np.linalg.norm(z[:, g : g + 10] @ (np.array(s) * d[g : g + 10]))) for s in itertools.product((-1, 1), repeat=min(10, p - g)))
            for g in range(0, p, 10)
        )

    got = box_norm_max(Z, d)
    assert got.shape == (2, 3)
    np.testing.assert_allclose(got, [[brute(z) for z in row] for row in Z], rtol=1e-13)


@pytest.mark.parametrize("p", [3, 10, 13])
def test_box_norm_vertices_are_where_box_norm_max_is_reached(p: int) -> None:
    """Each group's vertex gives that group's maximum: the groups' norms at the returned vertex add up to box_norm_max."""
    from iclsafe.dynamics.rigid_body_rows import box_norm_max, box_norm_vertices

    rng = np.random.default_rng(10 + p)
    for _ in range(20):
        Z, d = rng.normal(size=(7, p)), rng.uniform(0.0, 1.0, p)
        x = box_norm_vertices(Z, d)
        np.testing.assert_array_equal(np.abs(x), d)
        at_vertex = sum(float(np.linalg.norm(Z[:, g : g + 10] @ x[g : g + 10])) for g in range(0, p, 10))
        np.testing.assert_allclose(at_vertex, box_norm_max(Z, d), rtol=1e-13)


def test_the_rows_model_of_their_remainder_in_u_is_its_slope(arm: mujoco.MjModel) -> None:
    """The filter solves with the rows' first-order model in u; c_u carries the remainder's slope (through the gaps'
    dependence on the acceleration), checked against central differences of the remainder over the whole box, on 20
    random states. Joint limits are flat, so the left-out curvature term is zero and only g's tiny motion with q' differs
    (measured: at most 6e-8 relative)."""
    rng = np.random.default_rng(11)
    lo_b, hi_b = payload_box(arm, "link7", (0.0, 3.0), COM_LOWER, COM_UPPER, max_moment=0.005)
    lo, hi = np.concatenate([lo_b, np.zeros(3)]), np.concatenate([hi_b, np.full(3, 2.0)])
    own = body_parameters(arm, "link7")
    dynamics = RigidBodyDynamics(arm, {"link7": "full"}, UNCERTAIN_JOINTS, inertia_floor=np.concatenate([own, np.zeros(3)]))
    builder = dynamics.bind([joint_limit_barriers(arm, tuple(f"joint{i}" for i in range(1, 8)), margin=0.05)])
    ref, deviation = (lo + hi) / 2, (hi - lo) / 2
    context = BoundContext(ref, deviation, float(np.linalg.norm(deviation)), lo)
    errors = []
    for _ in range(20):
        q, v = random_state(arm, rng)
        dynamics.update(q, v, 0.0)
        step = builder.prepare(context)
        u = random_input(dynamics, rng, 0.5)
        rows = step.at(u)
        model = rows.c_u + np.einsum("ijm,j->im", rows.phi_u, ref)  # c_u less the linear part's -phi_u theta_ref
        box = dynamics.input_box()
        lo_u, hi_u = box if box is not None else (dynamics.u_lower, dynamics.u_upper)
        eps = 1e-4 * (hi_u - lo_u)
        fd = np.stack([(step.at(u + e * k).remainder - step.at(u - e * k).remainder) / (2 * e) for k, e in zip(np.eye(u.size), eps)], axis=1)
        assert np.abs(fd).max() > 0.0
        errors.append(float(np.linalg.norm(model - fd) / np.linalg.norm(fd)))
    print(f"relative error of the remainder's slope: median {np.median(errors):.2e}, max {max(errors):.2e}")
    assert max(errors) < 1e-5


def test_a_reference_where_the_inertia_is_not_positive_definite_is_moved_and_the_rows_stay_sound() -> None:
    """A corner of the payload box can hold parameters whose effective inertia is indefinite (icl's reference is the
    estimate projected onto the box): the rows move the reference toward the floor, widen the deviations by the move,
    and still hold for MuJoCo's true step. On the arm with motors: on the shipped one the servos' velocity gains,
    implicit under implicitfast, add dt kv (0.4-0.9 kg m^2) to every joint's inertia, and no corner is indefinite."""
    arm = panda_with_motors()
    rng = np.random.default_rng(8)
    lo_b, hi_b = payload_box(arm, "link7", (0.0, 3.0), COM_LOWER, COM_UPPER, max_moment=0.005)
    own = body_parameters(arm, "link7")
    floor = np.concatenate([own, np.zeros(3)])
    dynamics = RigidBodyDynamics(arm, {"link7": "full"}, UNCERTAIN_JOINTS, inertia_floor=floor)
    builder = dynamics.bind([joint_limit_barriers(arm, tuple(f"joint{i}" for i in range(1, 8)), margin=0.05)])
    truth = copy.deepcopy(arm)
    data = mujoco.MjData(truth)
    moved = 0
    for _ in range(400):
        q, v = random_state(arm, rng)
        dynamics.update(q, v, 0.0)
        corner = np.concatenate([np.where(rng.random(10) < 0.5, lo_b, hi_b), rng.uniform(0.0, 2.0, 3)])
        if np.linalg.eigvalsh(dynamics.effective_inertia(corner))[0] > 0.0:
            continue
        theta = np.concatenate([own + payload(rng), rng.uniform(0.0, 2.0, size=3)])
        deviation = np.abs(theta - corner) + 1e-9
        rows_of = builder.prepare(BoundContext(corner, deviation, float(np.linalg.norm(deviation)), corner - deviation))
        assert not np.allclose(rows_of.context.theta_ref, corner) and (rows_of.context.deviation >= deviation).all()
        u = random_input(dynamics, rng)
        rows = rows_of.at(u)
        set_body_parameters(truth, "link7", theta[:10])
        truth.dof_damping[[0, 1, 3]] = theta[10:]
        mujoco.mj_setConst(truth, data)
        data.qpos[:], data.qvel[:], data.ctrl[:] = q, v, u
        mujoco.mj_step(truth, data)
        if data.nefc:
            continue
        dynamics.update(np.array(data.qpos), np.array(data.qvel), 0.0)
        h_next = builder.prepare(BoundContext(theta, np.zeros(13), 0.0, theta)).h
        psi_true = ((1.0 + builder._lift * dynamics.dt) * h_next - rows.h) / dynamics.dt
        assert (rows.a @ u + rows.phi @ theta + rows.c - (psi_true - rows.target)).min() >= -1e-9
        moved += 1
    print(f"{moved} references moved")
    assert moved >= 5


def test_a_simple_body_is_refused_with_the_mjcf_fix() -> None:
    xml = '<mujoco><worldbody><body name="b"><joint name="j" axis="0 1 0"/><geom size="0.1" mass="1"/></body></worldbody></mujoco>'
    from iclsafe import ModelError

    with pytest.raises(ModelError, match="body 'b' is compiled as simple.*simple=.false."):
        MujocoPlant(mujoco.MjModel.from_xml_string(xml), (), {"b": "full"})


def test_the_midpoint_bound_holds_for_every_inertia_between_its_limits() -> None:
    """The inequality of the rows' midpoint bound (iclsafe.dynamics.rigid_body_rows): for F <= M <= U (positive
    definite), |x^T M^-1 y| <= |x^T C y| + ||x||_A ||y||_A with C = (F^-1 + U^-1)/2, A = (F^-1 - U^-1)/2, on 2000
    random draws of F, U - F >= 0, M between them and x, y; some draw comes within a factor 2 of the bound."""
    rng = np.random.default_rng(11)
    worst = 0.0
    for _ in range(2000):
        n = int(rng.integers(1, 8))
        G = rng.normal(size=(n, n))
        F = G @ G.T + 0.1 * np.eye(n)
        H = rng.normal(size=(n, n)) * rng.uniform(0.0, 3.0)
        gap = H @ H.T  # U - F
        values, vectors = np.linalg.eigh(gap)
        root = (vectors * np.sqrt(np.maximum(values, 0.0))) @ vectors.T
        w_values, w_vectors = np.linalg.eigh(rng.normal(size=(n, n)) + rng.normal(size=(n, n)).T)
        W = (w_vectors * rng.uniform(0.0, 1.0, n)) @ w_vectors.T  # 0 <= W <= I
        M = F + root @ W @ root
        F_inv, U_inv = np.linalg.inv(F), np.linalg.inv(F + gap)
        C, A = 0.5 * (F_inv + U_inv), 0.5 * (F_inv - U_inv)
        x, y = rng.normal(size=n), rng.normal(size=n)
        bound = abs(x @ C @ y) + np.sqrt(x @ A @ x) * np.sqrt(y @ A @ y)
        assert abs(x @ np.linalg.solve(M, y)) <= bound * (1 + 1e-9) + 1e-12
        worst = max(worst, abs(x @ np.linalg.solve(M, y)) / bound)
    assert worst > 0.5


def _corner_payloads(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    """Point masses of 0 and 3 kg at the corners of the centre-of-mass box, then ``n`` random consistent payloads."""
    out = []
    for m in (0.0, 3.0):
        for corner in itertools.product(*zip(COM_LOWER, COM_UPPER)):
            c = np.array(corner)
            I = m * (float(c @ c) * np.eye(3) - np.outer(c, c))
            out.append(np.array([m, *(m * c), *(I[i, j] for i, j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)))]))
    return out + [payload(rng) for _ in range(n)]


def test_box_rows_hold_for_every_consistent_payload_and_are_tighter_than_the_whole_box(arm: mujoco.MjModel) -> None:
    """The payload form's box rows (pieces of the payload's mass at the damping vertices, PayloadSet known), as built
    and refined where a row misses (mass, centre-of-mass box and a damping halved): at random states and inputs, over the whole box (robust) and random sub-boxes of it (icl), at least psi' - target of MuJoCo's
    true step for point masses at the centre-of-mass box's corners at 0 and 3 kg and random consistent payloads, at the
    dampings' vertices and inside; and closer to the true worst case than the rows of the whole box."""
    rng = np.random.default_rng(21)
    lo, hi, own, dynamics, builder, truth, data = _payload_arm(arm, with_payload_set=True)
    over_box, over_refined, over_whole, checked = [], [], [], 0
    for k in range(6):
        inside: list[np.ndarray] = []
        if k % 2 == 0:
            low, high = lo, hi
        else:  # a sub-box about a consistent payload
            inside.append(payload(rng))
            centre = np.concatenate([own + inside[0], rng.uniform(0.0, 2.0, 3)])
            half = rng.uniform(0.05, 0.3) * (hi - lo) / 2
            low, high = np.maximum(lo, centre - half), np.minimum(hi, centre + half)
        context = BoundContext(0.5 * (low + high), 0.5 * (high - low), float(np.linalg.norm(0.5 * (high - low))), low.copy())
        q, v = random_state(arm, rng)
        v *= 0.5
        dynamics.update(q, v, 0.0)
        u = random_input(dynamics, rng, 0.3)
        box = builder.box_rows(context)
        assert box is not None
        rows = box.at(u)
        np.testing.assert_array_equal(rows.phi, 0.0)
        W = rows.a @ u + rows.c
        refined = VertexStepRows(RigidBodyStepRows(builder, context), context, refine=True).at(u)
        W_refined = refined.a @ u + refined.c
        whole = builder.prepare(context).at(u)
        W_whole = whole.a @ u + whole.phi @ context.theta_ref + np.abs(whole.phi) @ context.deviation + whole.c
        worst = np.full(W.size, -np.inf)
        dampings = [np.array(d) for d in itertools.product(*zip(low[10:], high[10:]))] + [rng.uniform(low[10:], high[10:]) for _ in range(2)]
        for pi in inside + _corner_payloads(rng, 4):
            body = own + pi
            if np.any(body < low[:10] - 1e-12) or np.any(body > high[:10] + 1e-12):
                continue  # (not in this sub-box)
            for d in dampings[:: 1 if k % 2 == 0 else 3]:
                set_body_parameters(truth, "link7", body)
                truth.dof_damping[[0, 1, 3]] = d
                mujoco.mj_setConst(truth, data)
                data.qpos[:], data.qvel[:], data.ctrl[:] = q, v, u
                data.time = 0.0
                mujoco.mj_step(truth, data)
                assert data.nefc == 0
                dynamics.update(np.array(data.qpos), np.array(data.qvel), 0.0)
                h_next = builder.prepare(BoundContext(context.theta_ref, 0.0 * context.deviation, 0.0, context.theta_ref)).h
                dynamics.update(q, v, 0.0)
                gap = ((1.0 + builder._lift * dynamics.dt) * h_next - rows.h) / dynamics.dt - rows.target
                assert np.all(gap <= W_refined + 1e-9 * (1.0 + np.abs(W_refined))), (k, gap - W_refined)
                worst = np.maximum(worst, gap)
                checked += 1
        over_box.append(W - worst)
        over_refined.append(W_refined - worst)
        over_whole.append(W_whole - worst)
    box_over, refined_over, whole_over = np.concatenate(over_box), np.concatenate(over_refined), np.concatenate(over_whole)
    finite = np.isfinite(whole_over)
    print(f"checked {checked} models; rows with a finite bound: box {int(np.isfinite(box_over).sum())}, whole box "
          f"{int(finite.sum())} of {finite.size}; above the true worst, summed over the latter: box rows "
          f"{box_over[finite].sum():.4g} (refined {refined_over[finite].sum():.4g}), whole box's {whole_over[finite].sum():.4g}")
    assert checked >= 6 * 8
    assert np.isfinite(box_over).sum() >= finite.sum()
    assert box_over[finite].sum() <= 0.75 * whole_over[finite].sum()  # (measured: 1.27 against 1.90)
    # (the pieces' rows are linearised at their own centres: a cut piece's row need not be below its parent's, but
    # over the rows they are)
    assert refined_over[finite].sum() < box_over[finite].sum()


@pytest.mark.parametrize(
    ("body", "own_size", "mass", "message"),
    [
        ("link7", 10, (3.0, 1.0), "payload mass range (3.0, 1.0) must be 0 <= lo <= hi < inf"),
        ("link6", 10, (0.0, 1.0), "payload is for body 'link6' in the 'full' form only"),
        ("link7", 3, (0.0, 1.0), "payload.own must be 10 finite numbers"),
    ],
)
def test_a_bad_payload_set_is_refused_when_the_dynamics_are_made(arm: mujoco.MjModel, body: str, own_size: int, mass: tuple, message: str) -> None:  # type: ignore[type-arg]
    """One line naming the bad value, before any step (not on the first step whose box rows need it)."""
    own = body_parameters(arm, "link7")[:own_size]
    with pytest.raises(ConfigurationError) as err:
        RigidBodyDynamics(arm, {"link7": "full"}, UNCERTAIN_JOINTS, payload=PayloadSet(body, own, mass, COM_LOWER, COM_UPPER))
    assert message in str(err.value) and "\n" not in str(err.value)
