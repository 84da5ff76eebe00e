"""Loading MJCF models, checking that the method can serve them, and reading their known terms.

The method needs the Euler-Lagrange form of :class:`~iclsafe.dynamics.EulerLagrangeDynamics`,

    (s Mbar(q) + A) qddot + s cbar(q, qdot) + D(d) qdot = B u + f(q, qdot),

with the unknowns ``theta = [s, d_1, ..., d_k]`` (total mass, damping of each declared
uncertain joint) and these **known** terms, read from the MJCF:

- ``A``: joint armature and the armature of fixed tendons (a constant inertia that does not
  scale with the mass);
- ``f``: the passive forces the MJCF declares on joints that are *not* uncertain and on
  fixed tendons: viscous damping (known coefficients) and linear springs (``stiffness``,
  ``springref``);
- ``B``: constant moment arms, from actuators on hinge or slide joints (``gear``) and on
  fixed tendons (``coef`` times ``gear``), with a fixed gain (``<motor>``-like, or a servo);
- servos (a fixed gain and an affine bias: ``<position kp kv>``, ``<velocity>``, a ``<general>``
  servo): the input is the servo's ``ctrl``, ``B`` its gain times its moment arm, and the bias at
  ctrl 0 a known force linear in ``q`` and ``v`` (:func:`servo_terms`); implicitfast integrates its
  velocity part implicitly, which the fixed inertia then carries. A servo's ``forcerange`` is a limit
  on ctrl that moves with the state (:class:`~iclsafe.dynamics.servo_box.ServoForceBox`: the filter's box, per step);
- MuJoCo's Euler step treats all joint damping implicitly (``eulerdamp``, the default) or
  explicitly (``<flag eulerdamp="disable"/>``); both are modelled exactly.
- ``integrator="implicitfast"`` (what most arm models ship) is accepted where its step *is* that
  Euler step with implicit joint damping: implicitfast makes implicit the velocity derivatives of the
  passive and actuator forces (joint and tendon damping, an actuator's ``kv``; not the Coriolis
  terms), and with joint damping the only velocity-dependent force the two are the same step. That is
  checked per model when it is loaded, against MuJoCo itself (:func:`implicitfast_gap`: both
  integrators stepped from the same random states and inputs); a model where they differ (e.g. damping
  on a tendon) is refused with the gap measured. ``implicit`` and ``RK4`` are other steps (0.3-0.5 %
  per step on an arm) and are refused.

**Force limits become input limits** (:func:`input_limits`), where that is exact: MuJoCo clips an
actuator's force to its ``forcerange`` and the total actuator force on a joint or tendon to its
``actuatorfrcrange``. For a fixed-gain actuator (force ``= gain * ctrl``) the first is the control
range ``forcerange / gain``; for a joint or tendon that exactly one actuator drives, the second is
that actuator's control range ``actuatorfrcrange / moment`` (its generalized force on the joint is
``moment * ctrl``, its force on the tendon ``gain * ctrl``). Inside these ranges MuJoCo never clips,
so the filter's input box is the set of inputs the plant applies as given. A joint or tendon with
``actuatorfrcrange`` that several actuators drive is refused (their sum is clipped, which no input
box expresses).

**Collidable geoms are accepted**: a contact is a constraint force, like a joint limit, and the rows
and the data equation are exact while none is active; a step where MuJoCo's contact becomes active
stops the run, naming the two geoms and their bodies (keep them apart with barriers on the geoms'
positions or a keep-out capsule, as joint-limit barriers keep the joints off their limits).

Everything else that would add a term outside this form (equality constraints,
friction loss, gravity compensation, fluid forces, activation dynamics, actuator damping or
armature, spatial tendons, nonlinear springs or dampers, sleeping, plugins, another integrator)
is refused by :func:`check_supported` with one :class:`~iclsafe.exceptions.ModelError` that lists
every such feature of the model.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .exceptions import ConfigurationError, ModelError

_SCALAR_JOINTS = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
_DSBL = mujoco.mjtDisableBit


def _one_line(err: Exception) -> str:
    """MuJoCo's multi-line compiler message as one line."""
    return " ".join(str(err).split())


def load_model(source: str | Path, *, is_xml: bool = False) -> mujoco.MjModel:
    """Compile an MJCF model from a file path (or from an XML string with ``is_xml``).

    Raises:
        ModelError: The file does not exist or MuJoCo cannot compile it (MuJoCo's message,
            folded into one line).
    """
    if is_xml:
        try:
            return mujoco.MjModel.from_xml_string(str(source))
        except ValueError as err:
            raise ModelError(f"MuJoCo cannot compile the MJCF string: {_one_line(err)}") from None
    path = Path(source)
    if not path.is_file():
        raise ModelError(f"MJCF file not found: {str(path)!r} (give the path of an existing .xml file)")
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as err:
        raise ModelError(f"MuJoCo cannot compile {str(path)!r}: {_one_line(err)}") from None


def names(model: mujoco.MjModel, obj: mujoco.mjtObj, count: int) -> list[str]:
    """Names of the ``count`` objects of type ``obj`` (placeholders for unnamed ones)."""
    return [mujoco.mj_id2name(model, obj, i) or f"<unnamed {i}>" for i in range(count)]


def joint_names(model: mujoco.MjModel) -> list[str]:
    return names(model, mujoco.mjtObj.mjOBJ_JOINT, model.njnt)


def geom_label(model: mujoco.MjModel, geom: int) -> str:
    """``'name'``, or for an unnamed geom ``geom 3 of body 'link2'`` (what a user can find in the MJCF)."""
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, geom)
    if name:
        return repr(name)
    body = int(model.geom_bodyid[geom])
    body_name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body) or ("world" if body == 0 else f"<unnamed body {body}>")
    return f"geom {geom} of body {body_name!r}"


def uncertain_dofs(model: mujoco.MjModel, uncertain_joints: Sequence[str]) -> NDArray[np.int_]:
    """DoF indices of the declared uncertain joints, in declaration order.

    Raises:
        ModelError: A joint does not exist (the message lists the model's joints), is
            declared twice, or is not a hinge or slide joint.
    """
    if isinstance(uncertain_joints, str):
        uncertain_joints = [uncertain_joints]
    dofs: list[int] = []
    for name in uncertain_joints:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            raise ModelError(
                f"declared uncertain joint {name!r} does not exist in the model; its joints are {joint_names(model)}"
            )
        if int(model.jnt_type[jid]) not in _SCALAR_JOINTS:
            raise ModelError(f"uncertain joint {name!r} is not a hinge or slide joint (only scalar joints have a damping parameter here)")
        dof = int(model.jnt_dofadr[jid])
        if dof in dofs:
            raise ModelError(f"uncertain joint {name!r} is declared twice")
        dofs.append(dof)
    return np.array(dofs, dtype=int)


def _fixed_tendon(model: mujoco.MjModel, tendon: int) -> bool:
    start, count = int(model.tendon_adr[tendon]), int(model.tendon_num[tendon])
    return all(int(model.wrap_type[w]) == int(mujoco.mjtWrap.mjWRAP_JOINT) for w in range(start, start + count))


def _unclipped(model: mujoco.MjModel) -> mujoco.MjModel:
    """A copy of ``model`` that clips neither controls nor forces (``ctrlrange``, ``forcerange``, ``actuatorfrcrange``
    off): for reading the actuators' affine maps by unit probes."""
    probe = copy.deepcopy(model)
    probe.opt.disableflags |= int(_DSBL.mjDSBL_CLAMPCTRL)
    probe.actuator_forcelimited[:] = 0
    probe.jnt_actfrclimited[:] = 0
    if probe.ntendon:
        probe.tendon_actfrclimited[:] = 0
    return probe


def actuation_matrix(model: mujoco.MjModel) -> NDArray[np.float64]:
    """``B`` with ``qfrc_actuator = B u``, shape ``(nv, nu)``.

    Read from MuJoCo itself (one unit control per actuator, control clamping off), so joint
    gears, fixed-tendon coefficients and gains are all included. Constant for the
    transmissions :func:`check_supported` accepts.
    """
    probe = _unclipped(model)
    data = mujoco.MjData(probe)
    mujoco.mj_forward(probe, data)
    B = np.zeros((model.nv, model.nu))
    data.ctrl[:] = 0.0
    mujoco.mj_fwdActuation(probe, data)
    bias = data.qfrc_actuator.copy()  # (a servo's force at ctrl 0: its bias; 0 for a motor)
    for a in range(model.nu):
        data.ctrl[:] = 0.0
        data.ctrl[a] = 1.0
        mujoco.mj_fwdActuation(probe, data)
        B[:, a] = data.qfrc_actuator - bias
    return B


def has_servos(model: mujoco.MjModel) -> bool:
    """Whether an actuator has an affine bias (``<position>``, ``<velocity>``, a ``<general>`` servo)."""
    return bool(np.any(model.actuator_biastype == int(mujoco.mjtBias.mjBIAS_AFFINE)))


def servo_terms(model: mujoco.MjModel) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The generalized force of the actuators' affine biases at ctrl 0, ``f_b(q, v) = K q + D v + c``:
    ``(K, D, c)``, shapes ``(nv, nv)``, ``(nv, nv)``, ``(nv,)``. For a position servo on a joint (gear ``g``) that is
    ``-g^2 kp q - g^2 kv v``. Read from MuJoCo (``qfrc_actuator`` at ctrl 0, probed at unit ``q`` and ``v``), exact
    for the constant moment arms :func:`check_supported` accepts; zeros without servos."""
    nv = model.nv
    K, D, c = np.zeros((nv, nv)), np.zeros((nv, nv)), np.zeros(nv)
    if not has_servos(model):
        return K, D, c
    probe = _unclipped(model)
    data = mujoco.MjData(probe)

    def force(q: NDArray[np.float64], v: NDArray[np.float64]) -> NDArray[np.float64]:
        data.qpos[:], data.qvel[:], data.ctrl[:] = q, v, 0.0
        mujoco.mj_fwdPosition(probe, data)
        mujoco.mj_fwdVelocity(probe, data)
        mujoco.mj_fwdActuation(probe, data)
        return data.qfrc_actuator.copy()

    zero = np.zeros(nv)
    c[:] = force(np.zeros(model.nq), zero)
    for j in range(nv):  # (hinge and slide joints only: qpos and qvel have the same layout)
        e = np.zeros(nv)
        e[j] = 1.0
        K[:, j] = force(e, zero) - c
        D[:, j] = force(np.zeros(model.nq), e) - c
    return K, D, c


def armature_matrix(model: mujoco.MjModel) -> NDArray[np.float64]:
    """The known inertia that does not scale with the mass, shape ``(nv, nv)``.

    Joint armature (diagonal) plus the armature of fixed tendons (``a J^T J``, constant):
    the difference of MuJoCo's mass matrix with and without them.
    """
    plain = copy.deepcopy(model)
    plain.dof_armature[:] = 0.0
    if model.ntendon:
        plain.tendon_armature[:] = 0.0
    M = np.zeros((2, model.nv, model.nv))
    for i, m in enumerate((model, plain)):
        data = mujoco.MjData(m)
        mujoco.mj_forward(m, data)
        mujoco.mj_fullM(m, data, M[i])
    A = M[0] - M[1]
    return 0.5 * (A + A.T)


def inertia_weight(model: mujoco.MjModel, qpos: ArrayLike) -> NDArray[np.float64]:
    r"""The safety filter's ``input_weight`` for an arm: each actuator weighted by the acceleration it gives its own joint.

    ``w_j = (B^T M(q)^{-1} B)_{jj}``, divided by the smallest of them: the acceleration a unit input of actuator ``j``
    gives along its own transmission, relative to the least responsive actuator. ``sum_j w_j du_j^2`` is the diagonal
    of the kinetic metric :math:`\Delta\ddot q^T M \Delta\ddot q = \Delta u^T B^T M^{-1} B \Delta u` of a change
    ``du`` of the input; on the arm without armature (``models/gen3.xml``, at ``gen3.START``) the wrist's weight is
    770 times that of joint 2 (the least responsive), so the filter no longer meets its targets by spinning the
    wrist. Shape ``(nu,)``, dimensionless where every actuator's input has the same units (all hinges, say); ``M``
    is this model's at ``qpos`` (shape ``(nq,)``), armature included, ``B`` from :func:`actuation_matrix`.

    Raises:
        ConfigurationError: ``qpos`` is not ``nq`` finite numbers, or an actuator moves no joint.
    """
    q = np.asarray(qpos, dtype=float)
    if q.shape != (model.nq,) or not np.all(np.isfinite(q)):
        raise ConfigurationError(f"qpos must be {model.nq} finite numbers (nq), got {np.asarray(qpos).tolist()}")
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_forward(model, data)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    return response_weight(M, actuation_matrix(model), names(model, mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu))


def response_weight(M: NDArray[np.float64], B: NDArray[np.float64], actuators: Sequence[str] = ()) -> NDArray[np.float64]:
    """:func:`inertia_weight` from a mass matrix ``M`` ``(nv, nv)`` and ``B`` ``(nv, nu)`` (e.g. a dynamics form's
    nominal ones): ``diag(B^T M^-1 B)`` divided by its smallest entry, shape ``(nu,)``.

    Raises:
        ConfigurationError: An actuator (named from ``actuators`` where given) gets no positive response (it moves no
            joint, or ``M`` is not positive definite).
    """
    response = np.einsum("ij,ij->j", B, np.linalg.solve(M, B))
    idle = np.flatnonzero(~(response > 0.0))
    if idle.size:
        labels = [actuators[int(a)] if a < len(actuators) else int(a) for a in idle]
        raise ConfigurationError(
            f"actuators {labels} get no positive acceleration response (diag(B^T M^-1 B) = {response[idle].tolist()}): "
            "they move no joint, or the mass matrix is not positive definite"
        )
    return response / response.min()


def implicit_damping(model: mujoco.MjModel) -> bool:
    """Whether MuJoCo's step integrates joint damping implicitly: Euler with ``eulerdamp`` (the default), or
    ``implicitfast`` (always; it ignores ``eulerdamp``)."""
    if int(model.opt.integrator) == int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST):
        return True
    return not (int(model.opt.disableflags) & int(_DSBL.mjDSBL_EULERDAMP))


def _servo_damping_to_joints(model: mujoco.MjModel) -> None:
    """In place: each joint servo's velocity gain (``biasprm[2] = -kv``) moved to its joint's damping (``g^2 kv``),
    which Euler with ``eulerdamp`` integrates implicitly, as implicitfast does the servo's: the Euler twin of an
    implicitfast model (:func:`implicitfast_gap`). A servo on a tendon keeps its gain (the twin then differs)."""
    for a in range(model.nu):
        if int(model.actuator_biastype[a]) != int(mujoco.mjtBias.mjBIAS_AFFINE) or model.actuator_biasprm[a, 2] == 0.0:
            continue
        if int(model.actuator_trntype[a]) not in (int(mujoco.mjtTrn.mjTRN_JOINT), int(mujoco.mjtTrn.mjTRN_JOINTINPARENT)):
            continue
        gear = float(model.actuator_gear[a, 0])
        model.dof_damping[int(model.jnt_dofadr[int(model.actuator_trnid[a, 0])])] -= gear * gear * float(model.actuator_biasprm[a, 2])
        model.actuator_biasprm[a, 2] = 0.0


IMPLICITFAST_TOLERANCE = 1e-12
"""The largest relative gap between an implicitfast step and the Euler step (implicit damping) that
:func:`implicitfast_gap` takes as the same step (round-off)."""


def implicitfast_gap(model: mujoco.MjModel, samples: int = 8, seed: int = 0) -> float:
    """How far ``model``'s implicitfast step is from the Euler step with implicit joint damping: the largest
    ``|v1_fast - v1_euler| / (1 + |v1_euler|)`` (and the same for ``q1``) over ``samples`` random states and inputs,
    each integrator stepped by MuJoCo from the same state (constraints disabled in both: only the smooth dynamics
    is compared; contacts and limits are refused or stop a run on their own). 0 when they are the same step.

    The state is drawn around ``qpos0`` (a hinge or slide within its range where it has one), the velocities in
    ``[-1, 1]``, each control inside its ``ctrlrange`` (``[-1, 1]`` where it has none), force limits off (the filter
    keeps forces unclipped). A joint servo's velocity gain, which implicitfast also integrates implicitly, is moved to
    its joint's damping in the Euler twin."""
    fast, euler = copy.copy(model), copy.copy(model)
    for m in (fast, euler):
        m.opt.disableflags |= int(_DSBL.mjDSBL_CONSTRAINT)
        m.actuator_forcelimited[:] = 0  # (a clipped force is outside the form: the filter's box keeps forces unclipped)
    fast.opt.integrator = int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
    euler.opt.integrator = int(mujoco.mjtIntegrator.mjINT_EULER)
    euler.opt.disableflags &= ~int(_DSBL.mjDSBL_EULERDAMP)
    _servo_damping_to_joints(euler)
    d_fast, d_euler = mujoco.MjData(fast), mujoco.MjData(euler)
    rng = np.random.default_rng(seed)
    lo = np.where(model.actuator_ctrllimited.astype(bool), model.actuator_ctrlrange[:, 0], -1.0)
    hi = np.where(model.actuator_ctrllimited.astype(bool), model.actuator_ctrlrange[:, 1], 1.0)
    gap = 0.0
    for _ in range(samples):
        qpos = model.qpos0.copy()
        for j in range(model.njnt):
            if int(model.jnt_type[j]) in _SCALAR_JOINTS:
                a, b = model.jnt_range[j] if model.jnt_limited[j] else (-0.5, 0.5)
                qpos[model.jnt_qposadr[j]] = rng.uniform(a, b) if model.jnt_limited[j] else qpos[model.jnt_qposadr[j]] + rng.uniform(a, b)
        qvel, ctrl = rng.uniform(-1.0, 1.0, model.nv), rng.uniform(lo, hi)
        for m, d in ((fast, d_fast), (euler, d_euler)):
            mujoco.mj_resetData(m, d)
            d.qpos[:], d.qvel[:], d.ctrl[:] = qpos, qvel, ctrl
            mujoco.mj_step(m, d)
        for x, y in ((d_fast.qvel, d_euler.qvel), (d_fast.qpos, d_euler.qpos)):
            gap = max(gap, float(np.max(np.abs(x - y) / (1.0 + np.abs(y)), initial=0.0)))
    return gap


def possible_contacts(model: mujoco.MjModel) -> list[tuple[str, str]]:
    """The pairs of geoms (labels, :func:`geom_label`) that can touch: the explicit ``<contact><pair>``s, and those
    MuJoCo's collision filter lets through: on different bodies (not welded together), not a parent and its child
    unless one is the world, not an ``<exclude>``d pair of bodies, with matching ``contype``/``conaffinity``. Empty
    when contacts or constraints are disabled."""
    if int(model.opt.disableflags) & (int(_DSBL.mjDSBL_CONTACT) | int(_DSBL.mjDSBL_CONSTRAINT)):
        return []
    pairs = [(geom_label(model, int(g1)), geom_label(model, int(g2))) for g1, g2 in zip(model.pair_geom1, model.pair_geom2)]
    excluded = {(int(sig) >> 16, int(sig) & 0xFFFF) for sig in model.exclude_signature}
    filter_parent = not (int(model.opt.disableflags) & int(_DSBL.mjDSBL_FILTERPARENT))
    for i in range(model.ngeom):
        for j in range(i + 1, model.ngeom):
            bi, bj = int(model.geom_bodyid[i]), int(model.geom_bodyid[j])
            wi, wj = int(model.body_weldid[bi]), int(model.body_weldid[bj])
            if wi == wj or (bi, bj) in excluded or (bj, bi) in excluded:
                continue
            # MuJoCo filters parent-child pairs, except with the world body.
            if filter_parent and wi != 0 and wj != 0 and (
                int(model.body_weldid[model.body_parentid[wi]]) == wj or int(model.body_weldid[model.body_parentid[wj]]) == wi
            ):
                continue
            if (model.geom_contype[i] & model.geom_conaffinity[j]) or (model.geom_contype[j] & model.geom_conaffinity[i]):
                pairs.append((geom_label(model, i), geom_label(model, j)))
    return pairs


def _nonzero(values: NDArray[np.float64]) -> bool:
    return bool(np.any(np.asarray(values) != 0.0))


def unsupported_features(model: mujoco.MjModel, uncertain_joints: Sequence[str]) -> list[str]:
    """Every feature of ``model`` outside the declared form, each with why (empty if none).

    Listed family by family: options, joints, degrees of freedom, constraints, external forces,
    tendons, actuators, force limits. Uncertain joints without an actuator are looked for only when
    there is nothing else: that reads ``B`` from MuJoCo, which is constant only for a supported model.

    Raises:
        ModelError: The declared uncertain joints are themselves invalid (see :func:`uncertain_dofs`).
    """
    dofs = uncertain_dofs(model, uncertain_joints)
    problems = [
        *_option_problems(model, dofs),
        *_joint_problems(model),
        *_dof_problems(model),
        *_constraint_problems(model),
        *_external_force_problems(model),
        *_tendon_problems(model),
        *_actuator_problems(model),
        *_force_limit_problems(model),
    ]
    return problems or _unactuated_uncertain_joints(model, uncertain_joints, dofs)


def _option_problems(model: mujoco.MjModel, dofs: NDArray[np.int_]) -> list[str]:
    """Options outside the declared form: another integrator, sleeping, plugins, actuation or uncertain damping disabled."""
    problems: list[str] = []
    flags = int(model.opt.disableflags)
    integrator = int(model.opt.integrator)
    if integrator == int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST):
        gap = implicitfast_gap(model)
        if not gap <= IMPLICITFAST_TOLERANCE:
            problems.append(
                f"integrator implicitfast steps this model {gap:.2g} (relative) away from the Euler step the ICL data "
                "equation and the rows are exact for: it also makes implicit the velocity terms of tendon damping or "
                "of an actuator (kv, a velocity bias); move the damping to the joints, or set "
                '<option integrator="Euler"/>'
            )
    elif integrator != int(mujoco.mjtIntegrator.mjINT_EULER):
        kind = mujoco.mjtIntegrator(integrator).name.removeprefix("mjINT_")
        problems.append(
            f"integrator {kind} is not supported: the ICL data equation and the discrete-step rows are exact for "
            'MuJoCo\'s Euler step (and for implicitfast where it is that step); set <option integrator="implicitfast"/> '
            'or <option integrator="Euler"/>'
        )
    if int(model.opt.enableflags) & int(mujoco.mjtEnableBit.mjENBL_SLEEP):
        problems.append("sleeping bodies (enable flag 'sleep') freeze parts of the state; disable it")
    if model.nplugin:
        problems.append(f"the model uses {model.nplugin} engine plugin(s), whose forces are unknown to the method")
    if flags & int(_DSBL.mjDSBL_ACTUATION):
        problems.append("actuation is disabled (flag actuation='disable'): the filter's inputs would do nothing")
    if flags & int(_DSBL.mjDSBL_DAMPER) and _nonzero(model.dof_damping[dofs]):
        problems.append("damping is disabled (flag damper='disable') although uncertain joints declare damping")
    return problems


def _joint_problems(model: mujoco.MjModel) -> list[str]:
    """Joints that are not hinges or slides, and joint springs that are not linear."""
    problems: list[str] = []
    for j, name in enumerate(joint_names(model)):
        if int(model.jnt_type[j]) not in _SCALAR_JOINTS:
            problems.append(f"joint {name!r} is a free or ball joint; only hinge and slide joints are supported")
            continue
        if _nonzero(model.jnt_stiffnesspoly[j]):
            problems.append(f"joint {name!r} has a nonlinear spring (stiffnesspoly): only linear springs are a known term")
        if model.jnt_springyield[j] != 0.0 or int(model.jnt_plasticadr[j]) >= 0:
            problems.append(f"joint {name!r} has a yielding or plastic spring, a history-dependent force")
    return problems


def _dof_problems(model: mujoco.MjModel) -> list[str]:
    """Friction loss and nonlinear damping, per degree of freedom (named by its joint: one line per dof)."""
    problems: list[str] = []
    jnames = joint_names(model)
    for v in range(model.nv):
        name = jnames[int(model.dof_jntid[v])]
        if model.dof_frictionloss[v] != 0.0:
            problems.append(
                f"joint {name!r} has frictionloss {model.dof_frictionloss[v]:g}: dry friction is a constraint force "
                "outside the declared form (the method has no term for it); remove it (frictionloss=\"0\" on the joint "
                "or its default class)"
            )
        if _nonzero(model.dof_dampingpoly[v]):
            problems.append(f"joint {name!r} has nonlinear damping (dampingpoly): only viscous damping is modelled")
    return problems


def _constraint_problems(model: mujoco.MjModel) -> list[str]:
    """Constraint forces the model always has: equality constraints (unless disabled). Geoms that can collide are
    accepted: the rows are exact while no contact is active, and a step where one becomes active stops the run naming
    the two geoms (:func:`possible_contacts` lists the pairs that can touch)."""
    problems: list[str] = []
    if model.neq > 0 and not (int(model.opt.disableflags) & int(_DSBL.mjDSBL_EQUALITY)):
        listed = ", ".join(_equality_label(model, e) for e in range(model.neq))
        problems.append(
            f"the model has {model.neq} equality constraint(s) ({listed}): their forces are outside the declared form; "
            "remove each <equality> and what it ties: for a joint coupled to another (a gripper's second finger) "
            "delete that joint, so the finger moves with its body; for a weld, merge the two bodies"
        )
    return problems


def _equality_label(model: mujoco.MjModel, e: int) -> str:
    """``joint tying 'j2' and 'j1'``, ``weld 'w' tying 'hand' and 'world'``, ``flex 'f'``: an equality constraint, its
    name and, for the kinds that tie two joints, tendons, bodies or sites, what it ties (an unnamed one by ``#id``)."""
    kind = mujoco.mjtEq(int(model.eq_type[e])).name.removeprefix("mjEQ_").lower()
    name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_EQUALITY, e)
    label = f"{kind}{f' {name!r}' if name else ''}"
    objects = {"joint": mujoco.mjtObj.mjOBJ_JOINT, "tendon": mujoco.mjtObj.mjOBJ_TENDON, "weld": mujoco.mjtObj.mjOBJ_BODY,
               "connect": mujoco.mjtObj.mjOBJ_BODY}
    if kind not in objects:
        return label
    obj = mujoco.mjtObj.mjOBJ_SITE if int(model.eq_objtype[e]) == int(mujoco.mjtObj.mjOBJ_SITE) else objects[kind]
    ties = []
    for i in (int(model.eq_obj1id[e]), int(model.eq_obj2id[e])):
        if i < 0:
            continue
        world = obj == mujoco.mjtObj.mjOBJ_BODY and i == 0
        ties.append(repr(mujoco.mj_id2name(model, obj, i) or ("world" if world else f"#{i}")))
    return f"{label} tying {' and '.join(ties)}"


def _external_force_problems(model: mujoco.MjModel) -> list[str]:
    """Forces from outside the bodies' dynamics: gravity compensation and fluid (density, viscosity) forces."""
    problems: list[str] = []
    if _nonzero(model.body_gravcomp):
        problems.append("gravity compensation (gravcomp) is not supported: it would be a force the estimator cannot see")
    if model.opt.density != 0.0 or model.opt.viscosity != 0.0:
        problems.append("fluid forces (option density/viscosity) are outside the declared form; set both to 0")
    return problems


def _tendon_problems(model: mujoco.MjModel) -> list[str]:
    """Tendons outside the known terms: passive spatial tendons, friction loss, nonlinear or history-dependent springs."""
    problems: list[str] = []
    for t, name in enumerate(names(model, mujoco.mjtObj.mjOBJ_TENDON, model.ntendon)):
        passive = model.tendon_stiffness[t] != 0.0 or model.tendon_damping[t] != 0.0 or model.tendon_armature[t] != 0.0
        if passive and not _fixed_tendon(model, t):
            problems.append(
                f"tendon {name!r} is spatial and has stiffness, damping or armature: only fixed tendons have constant moment arms"
            )
        if model.tendon_frictionloss[t] != 0.0:
            problems.append(f"tendon {name!r} has frictionloss: dry friction is outside the declared form")
        if _nonzero(model.tendon_dampingpoly[t]) or _nonzero(model.tendon_stiffnesspoly[t]):
            problems.append(f"tendon {name!r} has a nonlinear spring or damper (stiffnesspoly/dampingpoly)")
        if model.tendon_springyield[t] != 0.0 or int(model.tendon_plasticadr[t]) >= 0:
            problems.append(f"tendon {name!r} has a yielding or plastic spring, a history-dependent force")
    return problems


def _actuator_problems(model: mujoco.MjModel) -> list[str]:
    """No actuators at all, or actuators that are not ``<motor>``-like on a joint or fixed tendon (one actuator after another)."""
    problems: list[str] = []
    if model.nu == 0:
        problems.append("the model has no actuators; the safety filter needs inputs")
    for a, name in enumerate(names(model, mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu)):
        transmission = _transmission_problem(model, a, name)
        if transmission is not None:
            problems.append(transmission)
        problems.extend(_actuator_force_problems(model, a, name))
    return problems


def _transmission_problem(model: mujoco.MjModel, a: int, name: str) -> str | None:
    """Why actuator ``a`` has no constant moment arm (a free or ball joint, a spatial tendon, a site ...); None if it has."""
    trn = int(model.actuator_trntype[a])
    target = int(model.actuator_trnid[a, 0])
    if trn in (int(mujoco.mjtTrn.mjTRN_JOINT), int(mujoco.mjtTrn.mjTRN_JOINTINPARENT)):
        if int(model.jnt_type[target]) not in _SCALAR_JOINTS:
            return f"actuator {name!r} drives a free or ball joint"
        return None
    if trn == int(mujoco.mjtTrn.mjTRN_TENDON):
        if not _fixed_tendon(model, target):
            return f"actuator {name!r} drives a spatial tendon, whose moment arm changes with q; only fixed tendons are supported"
        return None
    kind = mujoco.mjtTrn(trn).name.removeprefix("mjTRN_").lower()
    return f"actuator {name!r} has a {kind} transmission; only joints and fixed tendons (constant moment arms) are supported"


def _actuator_force_problems(model: mujoco.MjModel, a: int, name: str) -> list[str]:
    """Why the force of actuator ``a`` is not ``gear * ctrl`` in the step it is applied, within a valid control range."""
    problems: list[str] = []
    if int(model.actuator_dyntype[a]) != int(mujoco.mjtDyn.mjDYN_NONE):
        problems.append(f"actuator {name!r} has activation dynamics; the filter needs u to act directly (use <motor>)")
    fixed_gain = int(model.actuator_gaintype[a]) == int(mujoco.mjtGain.mjGAIN_FIXED)
    bias = int(model.actuator_biastype[a])
    if not fixed_gain or bias not in (int(mujoco.mjtBias.mjBIAS_NONE), int(mujoco.mjtBias.mjBIAS_AFFINE)):
        problems.append(
            f"actuator {name!r} has a non-fixed gain or a non-affine bias; use <motor> (force = gear * ctrl) or a servo "
            "(<position>, <velocity>, <general> with gaintype fixed and biastype affine)"
        )
    elif bias == int(mujoco.mjtBias.mjBIAS_AFFINE) and _servo_joint_force_limited(model, a):
        problems.append(
            f"servo {name!r} drives a joint with actuatorfrcrange: with a servo that is a limit on ctrl that moves with "
            "the state, which is not supported yet; remove the joint's actuatorfrcrange"
        )
    elif bias == int(mujoco.mjtBias.mjBIAS_AFFINE) and model.actuator_forcelimited[a] and not model.actuator_gainprm[a, 0] > 0.0:
        problems.append(f"servo {name!r} has forcerange and a gain {model.actuator_gainprm[a, 0]:g}: a force-limited servo needs a gain > 0")
    if model.actuator_armature[a] != 0.0 or model.actuator_damping[a] != 0.0 or _nonzero(model.actuator_dampingpoly[a]):
        problems.append(f"actuator {name!r} has armature or damping of its own; put them on the joint instead")
    if model.actuator_delay[a] != 0.0 or _nonzero(model.actuator_history[a]):
        problems.append(f"actuator {name!r} has a delay: u must act in the step it is applied")
    lo, hi = model.actuator_ctrlrange[a]
    if model.actuator_ctrllimited[a] and not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        problems.append(f"actuator {name!r} has ctrlrange [{lo:g}, {hi:g}]; need finite lo < hi")
    joint = _joint_range_as_ctrlrange(model, a)
    if joint is not None and fixed_gain and int(model.actuator_biastype[a]) == int(mujoco.mjtBias.mjBIAS_NONE):
        problems.append(
            f"motor {name!r} has the range of its joint {joint!r} as its ctrlrange [{lo:g}, {hi:g}]: a position servo's "
            f"ctrlrange (in rad or m) left on a motor would be a torque limit of [{lo:g}, {hi:g}]; set the motor's "
            "ctrlrange to the forces it can give (the servo's forcerange), or keep the position actuator"
        )
    return problems


def _servo_joint_force_limited(model: mujoco.MjModel, a: int) -> bool:
    """Whether actuator ``a`` drives a joint or tendon with ``actuatorfrcrange`` (through a joint or tendon transmission)."""
    target = int(model.actuator_trnid[a, 0])
    trn = int(model.actuator_trntype[a])
    if trn in (int(mujoco.mjtTrn.mjTRN_JOINT), int(mujoco.mjtTrn.mjTRN_JOINTINPARENT)):
        return bool(model.jnt_actfrclimited[target])
    return trn == int(mujoco.mjtTrn.mjTRN_TENDON) and bool(model.tendon_actfrclimited[target])


def _joint_range_as_ctrlrange(model: mujoco.MjModel, a: int) -> str | None:
    """The name of the joint actuator ``a`` drives when its control range is that joint's range (to round-off), it has
    gear 1, and the range is not whole numbers (``-1 1`` may well be a torque limit; ``-2.8973 2.8973`` is the range
    of a position servo's target)."""
    joint_transmissions = (int(mujoco.mjtTrn.mjTRN_JOINT), int(mujoco.mjtTrn.mjTRN_JOINTINPARENT))
    if not model.actuator_ctrllimited[a] or int(model.actuator_trntype[a]) not in joint_transmissions:
        return None
    j = int(model.actuator_trnid[a, 0])
    if not model.jnt_limited[j] or int(model.jnt_type[j]) not in _SCALAR_JOINTS or model.actuator_gear[a, 0] != 1.0:
        return None
    ctrlrange = model.actuator_ctrlrange[a]
    if not np.allclose(ctrlrange, model.jnt_range[j], rtol=1e-9, atol=1e-12) or np.all(ctrlrange == np.round(ctrlrange)):
        return None
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j) or f"<unnamed {j}>"


def _unactuated_uncertain_joints(model: mujoco.MjModel, uncertain_joints: Sequence[str], dofs: NDArray[np.int_]) -> list[str]:
    """The declared uncertain joints no actuator acts on (their damping would not enter the input constraints)."""
    B = actuation_matrix(model)
    return [
        f"uncertain joint {name!r} has no actuator acting on it: the method needs every damped "
        "joint to be actuated so its damping enters the input constraints through B"
        for name, dof in zip(uncertain_joints, dofs)
        if not np.any(B[dof] != 0.0)
    ]


def _drivers(model: mujoco.MjModel) -> tuple[dict[int, list[int]], dict[int, list[int]]]:
    """The actuators driving each joint (by ``qfrc_actuator``, any transmission) and each tendon (tendon transmissions)."""
    joints: dict[int, list[int]] = {}
    tendons: dict[int, list[int]] = {}
    if model.nu == 0:
        return joints, tendons
    B = actuation_matrix(model)
    for j in range(model.njnt):
        if int(model.jnt_type[j]) in _SCALAR_JOINTS:
            joints[j] = [a for a in range(model.nu) if B[int(model.jnt_dofadr[j]), a] != 0.0]
    for a in range(model.nu):
        if int(model.actuator_trntype[a]) == int(mujoco.mjtTrn.mjTRN_TENDON):
            tendons.setdefault(int(model.actuator_trnid[a, 0]), []).append(a)
    return joints, tendons


def _force_limit_problems(model: mujoco.MjModel) -> list[str]:
    """The force limits :func:`input_limits` cannot fold into the input box (module docstring)."""
    problems: list[str] = []
    anames = names(model, mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu)
    for a in range(model.nu):
        if model.actuator_forcelimited[a] and int(model.actuator_gaintype[a]) == int(mujoco.mjtGain.mjGAIN_FIXED):
            if model.actuator_gainprm[a, 0] == 0.0:
                problems.append(f"actuator {anames[a]!r} has gain 0 and a forcerange")
    joints, tendons = _drivers(model)
    jnames = joint_names(model)
    for j, drivers in joints.items():
        if model.jnt_actfrclimited[j] and len(drivers) > 1:
            lo, hi = model.jnt_actfrcrange[j]
            problems.append(
                f"joint {jnames[j]!r} has actuatorfrcrange [{lo:g}, {hi:g}] and is driven by {len(drivers)} actuators "
                f"{[anames[a] for a in drivers]}: MuJoCo clips their sum, which no input box can express; "
                "drive it with one actuator, or move the limit to each actuator's ctrlrange or forcerange"
            )
    tnames = names(model, mujoco.mjtObj.mjOBJ_TENDON, model.ntendon)
    for t, drivers in tendons.items():
        if model.tendon_actfrclimited[t] and len(drivers) > 1:
            lo, hi = model.tendon_actfrcrange[t]
            problems.append(
                f"tendon {tnames[t]!r} has actuatorfrcrange [{lo:g}, {hi:g}] and is driven by {len(drivers)} actuators "
                f"{[anames[a] for a in drivers]}: MuJoCo scales their forces by their sum, which no input box can express"
            )
    return problems


def _intersect(lo: NDArray[np.float64], hi: NDArray[np.float64], a: int, bound: tuple[float, float], factor: float) -> None:
    """Narrow ``[lo_a, hi_a]`` to the controls whose ``factor * ctrl`` lies in ``bound``."""
    if factor == 0.0:
        return
    first, second = bound[0] / factor, bound[1] / factor
    lo[a] = max(lo[a], min(first, second))
    hi[a] = min(hi[a], max(first, second))


def input_limits(model: mujoco.MjModel) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The controls the plant applies as given, shape ``(nu,)`` each (``+-inf`` where unlimited).

    ``ctrlrange`` (where ``ctrllimited``), narrowed by every force limit that folds into it exactly
    (module docstring): the actuator's ``forcerange`` over its gain, and the ``actuatorfrcrange`` of
    a joint or tendon that only this actuator drives, over its moment arm (joints) or gain (tendons).

    Raises:
        ModelError: A force limit leaves an actuator no control (an empty range).
    """
    limited = model.actuator_ctrllimited.astype(bool)
    lo = np.where(limited, model.actuator_ctrlrange[:, 0], -np.inf).astype(float)
    hi = np.where(limited, model.actuator_ctrlrange[:, 1], np.inf).astype(float)
    fixed = model.actuator_gaintype == int(mujoco.mjtGain.mjGAIN_FIXED)
    motor = fixed & (model.actuator_biastype == int(mujoco.mjtBias.mjBIAS_NONE))
    for a in range(model.nu):
        if model.actuator_forcelimited[a] and motor[a]:  # (a servo's forcerange moves with the state: ServoForceBox)
            _intersect(lo, hi, a, tuple(model.actuator_forcerange[a]), float(model.actuator_gainprm[a, 0]))
    joints, tendons = _drivers(model)
    if any(model.jnt_actfrclimited[j] for j in joints) or any(model.tendon_actfrclimited[t] for t in tendons):
        B = actuation_matrix(model)
        for j, drivers in joints.items():
            if model.jnt_actfrclimited[j] and len(drivers) == 1:
                a = drivers[0]
                _intersect(lo, hi, a, tuple(model.jnt_actfrcrange[j]), float(B[int(model.jnt_dofadr[j]), a]))
        for t, drivers in tendons.items():
            if model.tendon_actfrclimited[t] and len(drivers) == 1:
                a = drivers[0]
                _intersect(lo, hi, a, tuple(model.tendon_actfrcrange[t]), float(model.actuator_gainprm[a, 0]) if fixed[a] else 0.0)
    empty = np.flatnonzero(lo > hi)
    if empty.size:
        anames = names(model, mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu)
        raise ModelError(
            f"the force limits leave actuator {anames[int(empty[0])]!r} no control: its ctrlrange, forcerange and the "
            "actuatorfrcrange of what it drives do not overlap"
        )
    return lo, hi


def check_supported(model: mujoco.MjModel, uncertain_joints: Sequence[str]) -> None:
    """Refuse models whose dynamics are not of the declared Euler-Lagrange form.

    Raises:
        ModelError: listing every unsupported feature of the model and why, in one message.
    """
    problems = unsupported_features(model, uncertain_joints)
    if len(problems) == 1:
        raise ModelError(f"the model has a feature outside the declared form: {problems[0]}")
    if problems:
        listed = "; ".join(f"({i}) {p}" for i, p in enumerate(problems, 1))
        raise ModelError(f"the model has {len(problems)} features outside the declared form: {listed}")


@dataclass(frozen=True)
class KnownTerms:
    """What the controller knows of an MJCF beyond its geometry (see the module docstring).

    Attributes:
        armature: ``A``, the constant inertia that does not scale with the mass, ``(nv, nv)``.
        damping: Known viscous damping of each dof (0 for the uncertain ones), ``(nv,)`` [N s/m or N m s/rad].
        implicit_damping: MuJoCo's step treats joint damping implicitly (Euler with ``eulerdamp``, or implicitfast).
        uncertain_dofs: DoF of each declared uncertain joint, ``(k,)``.
    """

    armature: NDArray[np.float64]
    damping: NDArray[np.float64]
    implicit_damping: bool
    uncertain_dofs: NDArray[np.int_]


def known_terms(model: mujoco.MjModel, uncertain_joints: Sequence[str]) -> KnownTerms:
    """The known terms of a supported model."""
    dofs = uncertain_dofs(model, uncertain_joints)
    damping = model.dof_damping.astype(float).copy()
    damping[dofs] = 0.0
    if int(model.opt.disableflags) & int(_DSBL.mjDSBL_DAMPER):
        damping[:] = 0.0
    return KnownTerms(
        armature=armature_matrix(model),
        damping=damping,
        implicit_damping=implicit_damping(model),
        uncertain_dofs=dofs,
    )


def true_parameters(model: mujoco.MjModel, uncertain_joints: Sequence[str]) -> NDArray[np.float64]:
    """The true ``theta = [s, d_1, ..., d_k]`` written in the MJCF.

    For evaluation only (summaries, the ``oracle`` mode, checks of the certificate):
    the estimator, the filter and the nominal controller never call this.
    """
    dofs = uncertain_dofs(model, uncertain_joints)
    return np.concatenate([[mujoco.mj_getTotalmass(model)], model.dof_damping[dofs]])
