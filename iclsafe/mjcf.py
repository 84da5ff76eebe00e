"""Loading MJCF models and checking that the method can serve them.

The method needs the Euler-Lagrange form of ``iclsafe.dynamics.EulerLagrangeDynamics``:

    s (Mbar(q) qddot + cbar(q, qdot)) + D(d) qdot = B u

Everything in an MJCF that would add a term outside this form (contacts, equality
constraints, springs, armature, friction loss, actuator dynamics or bias, known
damping on joints not declared uncertain, ...) is refused here with a
:class:`~iclsafe.exceptions.ModelError` that says what and why, instead of silently
breaking the data equation the estimator relies on.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

from .exceptions import ModelError

_SCALAR_JOINTS = (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))


def load_model(source: str | Path, *, is_xml: bool = False) -> mujoco.MjModel:
    """Compile an MJCF model from a file path (or from an XML string with ``is_xml``).

    Raises:
        ModelError: The file does not exist or MuJoCo cannot compile it.
    """
    if is_xml:
        try:
            return mujoco.MjModel.from_xml_string(str(source))
        except ValueError as err:
            raise ModelError(f"MuJoCo cannot compile the MJCF string: {err}") from None
    path = Path(source)
    if not path.is_file():
        raise ModelError(f"MJCF file not found: {str(path)!r} (give the path of an existing .xml file)")
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as err:
        raise ModelError(f"MuJoCo cannot compile {str(path)!r}: {err}") from None


def names(model: mujoco.MjModel, obj: mujoco.mjtObj, count: int) -> list[str]:
    """Names of the ``count`` objects of type ``obj`` (placeholders for unnamed ones)."""
    return [mujoco.mj_id2name(model, obj, i) or f"<unnamed {i}>" for i in range(count)]


def joint_names(model: mujoco.MjModel) -> list[str]:
    return names(model, mujoco.mjtObj.mjOBJ_JOINT, model.njnt)


def uncertain_dofs(model: mujoco.MjModel, uncertain_joints: Sequence[str]) -> NDArray[np.int_]:
    """DoF indices of the declared uncertain joints, in declaration order.

    Raises:
        ModelError: A joint does not exist (the message lists the model's joints), is
            declared twice, or is not a hinge or slide joint.
    """
    if isinstance(uncertain_joints, str):
        uncertain_joints = [uncertain_joints]
    dofs = []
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


def actuation_matrix(model: mujoco.MjModel) -> NDArray[np.float64]:
    """``B`` with ``qfrc_actuator = B u``, shape ``(nv, nu)`` (joint transmissions, fixed gains)."""
    B = np.zeros((model.nv, model.nu))
    for a in range(model.nu):
        jid = int(model.actuator_trnid[a, 0])
        B[int(model.jnt_dofadr[jid]), a] = float(model.actuator_gear[a, 0]) * float(model.actuator_gainprm[a, 0])
    return B


def _possible_contacts(model: mujoco.MjModel) -> tuple[str, str] | None:
    if int(model.opt.disableflags) & (int(mujoco.mjtDisableBit.mjDSBL_CONTACT) | int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)):
        return None
    filter_parent = not (int(model.opt.disableflags) & int(mujoco.mjtDisableBit.mjDSBL_FILTERPARENT))
    for i in range(model.ngeom):
        for j in range(i + 1, model.ngeom):
            bi, bj = int(model.geom_bodyid[i]), int(model.geom_bodyid[j])
            wi, wj = int(model.body_weldid[bi]), int(model.body_weldid[bj])
            if wi == wj:
                continue
            # MuJoCo filters parent-child pairs, except with the world body.
            if filter_parent and wi != 0 and wj != 0 and (
                int(model.body_weldid[model.body_parentid[wi]]) == wj or int(model.body_weldid[model.body_parentid[wj]]) == wi
            ):
                continue
            if (model.geom_contype[i] & model.geom_conaffinity[j]) or (model.geom_contype[j] & model.geom_conaffinity[i]):
                gname = names(model, mujoco.mjtObj.mjOBJ_GEOM, model.ngeom)
                return gname[i], gname[j]
    return None


def check_supported(model: mujoco.MjModel, uncertain_joints: Sequence[str]) -> None:
    """Refuse models whose dynamics are not of the declared Euler-Lagrange form.

    Raises:
        ModelError: naming the first unsupported feature and why it is unsupported.
    """
    dofs = uncertain_dofs(model, uncertain_joints)
    jnames = joint_names(model)
    if int(model.opt.integrator) != int(mujoco.mjtIntegrator.mjINT_EULER):
        kind = mujoco.mjtIntegrator(model.opt.integrator).name.removeprefix("mjINT_")
        raise ModelError(
            f"integrator {kind} is not supported: the ICL data equation is exact for MuJoCo's Euler "
            'integrator; set <option integrator="Euler"/>'
        )
    for j in range(model.njnt):
        if int(model.jnt_type[j]) not in _SCALAR_JOINTS:
            raise ModelError(f"joint {jnames[j]!r} is a free or ball joint; only hinge and slide joints are supported")
        if model.jnt_stiffness[j] != 0.0:
            raise ModelError(f"joint {jnames[j]!r} has stiffness {model.jnt_stiffness[j]}: springs are outside the declared form; remove it")
    for v in range(model.nv):
        jn = jnames[int(model.dof_jntid[v])]
        if model.dof_armature[v] != 0.0:
            raise ModelError(
                f"joint {jn!r} has armature {model.dof_armature[v]}: armature does not scale with the mass, "
                "so it is outside the declared form; remove it"
            )
        if model.dof_frictionloss[v] != 0.0:
            raise ModelError(f"joint {jn!r} has frictionloss {model.dof_frictionloss[v]}: dry friction is outside the declared form")
        if model.dof_damping[v] != 0.0 and v not in dofs:
            raise ModelError(
                f"joint {jn!r} has damping {model.dof_damping[v]} but is not declared uncertain; "
                "declare it (its damping becomes a parameter) or set its damping to 0"
            )
    if model.neq > 0 and not (int(model.opt.disableflags) & int(mujoco.mjtDisableBit.mjDSBL_EQUALITY)):
        raise ModelError(
            f"the model has {model.neq} equality constraint(s): constraint forces are outside the declared form"
        )
    pair = _possible_contacts(model)
    if pair is not None:
        raise ModelError(
            f"geoms {pair[0]!r} and {pair[1]!r} can collide: contact forces are outside the declared form; "
            'disable contacts (<option><flag contact="disable"/></option>) or set contype="0" conaffinity="0"'
        )
    if np.any(model.body_gravcomp != 0.0):
        raise ModelError("gravity compensation (gravcomp) is not supported: it would be a force the estimator cannot see")
    if model.opt.density != 0.0 or model.opt.viscosity != 0.0:
        raise ModelError("fluid forces (option density/viscosity) are outside the declared form; set both to 0")
    if model.ntendon and (np.any(model.tendon_stiffness != 0) or np.any(model.tendon_damping != 0)):
        raise ModelError("tendon stiffness or damping is outside the declared form")
    if model.nu == 0:
        raise ModelError("the model has no actuators; the safety filter needs inputs")
    anames = names(model, mujoco.mjtObj.mjOBJ_ACTUATOR, model.nu)
    for a in range(model.nu):
        if int(model.actuator_trntype[a]) != int(mujoco.mjtTrn.mjTRN_JOINT):
            raise ModelError(f"actuator {anames[a]!r}: only joint transmissions are supported")
        if int(model.actuator_dyntype[a]) != int(mujoco.mjtDyn.mjDYN_NONE):
            raise ModelError(f"actuator {anames[a]!r} has activation dynamics; the filter needs u to act directly (use <motor>)")
        if int(model.actuator_gaintype[a]) != int(mujoco.mjtGain.mjGAIN_FIXED) or int(model.actuator_biastype[a]) != int(mujoco.mjtBias.mjBIAS_NONE):
            raise ModelError(f"actuator {anames[a]!r} has a non-fixed gain or a bias; use <motor> (force = gear * ctrl)")
        if model.actuator_forcelimited[a]:
            raise ModelError(f"actuator {anames[a]!r} is forcelimited; express the limit as ctrlrange instead")
        if hasattr(model, "actuator_armature") and model.actuator_armature[a] != 0.0:
            raise ModelError(f"actuator {anames[a]!r} has armature; armature is outside the declared form")
    B = actuation_matrix(model)
    for name, dof in zip(uncertain_joints, dofs):
        if not np.any(B[dof] != 0.0):
            raise ModelError(
                f"uncertain joint {name!r} has no actuator acting on it: the method needs every damped "
                "joint to be actuated so its damping enters the input constraints through B"
            )


def true_parameters(model: mujoco.MjModel, uncertain_joints: Sequence[str]) -> NDArray[np.float64]:
    """The true ``theta = [s, d_1, ..., d_k]`` written in the MJCF.

    For evaluation only (summaries, the ``oracle`` mode, checks of the certificate):
    the estimator, the filter and the nominal controller never call this.
    """
    dofs = uncertain_dofs(model, uncertain_joints)
    return np.concatenate([[mujoco.mj_getTotalmass(model)], model.dof_damping[dofs]])
