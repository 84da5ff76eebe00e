"""A MuJoCo simulation of an MJCF model: the truth."""

from __future__ import annotations

import math
import copy
from collections.abc import Mapping, Sequence

import mujoco
import numpy as np
from numpy.typing import NDArray

from .. import mjcf
from ..mujoco_calls import BAD_VALUE_WARNINGS
from ..exceptions import ConfigurationError, FaultError, ModelError
from ..dynamics.body_inertia import OPTIONS, body_parameters, set_body_parameters
from ..dynamics.rigid_body import true_parameters
from .plant import Plant



def active_constraints(model: mujoco.MjModel, data: mujoco.MjData) -> list[str]:
    """What each active constraint of ``data`` is, named: ``LIMIT_JOINT on joint 'j' (range [lo, hi], q = ...)``,
    ``CONTACT between geom 'a' (body 'A') and geom 'b' (body 'B')``, ``EQUALITY 'e'``, ... (one entry per constraint,
    in MuJoCo's order, duplicates dropped: a contact has several rows)."""
    found: list[str] = []
    for kind, index in zip(data.efc_type, data.efc_id):
        name = mujoco.mjtConstraint(int(kind)).name.removeprefix("mjCNSTR_")
        if name == "LIMIT_JOINT":
            j = int(index)
            entry = f"LIMIT_JOINT on joint {_name(model, mujoco.mjtObj.mjOBJ_JOINT, j)}"
            if int(model.jnt_type[j]) in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                lo, hi = model.jnt_range[j]
                entry += f" (range [{lo:g}, {hi:g}], q = {data.qpos[model.jnt_qposadr[j]]:.4g} after the step)"
        elif name.startswith("CONTACT"):
            contact = data.contact[int(index)]
            sides = [_geom(model, int(g)) if int(g) >= 0 else f"flex #{int(f)}" for g, f in zip(contact.geom, contact.flex)]
            entry = f"CONTACT between {sides[0]} and {sides[1]}"
        elif name == "LIMIT_TENDON":
            entry = f"LIMIT_TENDON on tendon {_name(model, mujoco.mjtObj.mjOBJ_TENDON, int(index))}"
        elif name == "EQUALITY":
            entry = f"EQUALITY {_name(model, mujoco.mjtObj.mjOBJ_EQUALITY, int(index))}"
        elif name == "FRICTION_DOF":
            entry = f"FRICTION_DOF on joint {_name(model, mujoco.mjtObj.mjOBJ_JOINT, int(model.dof_jntid[int(index)]))}"
        elif name == "FRICTION_TENDON":
            entry = f"FRICTION_TENDON on tendon {_name(model, mujoco.mjtObj.mjOBJ_TENDON, int(index))}"
        else:
            entry = name
        if entry not in found:
            found.append(entry)
    return found


def _name(model: mujoco.MjModel, kind: mujoco.mjtObj, index: int) -> str:
    return repr(mujoco.mj_id2name(model, kind, index) or f"#{index}")


def _geom(model: mujoco.MjModel, geom: int) -> str:
    label = mjcf.geom_label(model, geom)
    if not mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, geom):
        return label  # ("geom 3 of body 'link2'")
    return f"geom {label} (body {_name(model, mujoco.mjtObj.mjOBJ_BODY, int(model.geom_bodyid[geom]))})"


class MujocoPlant(Plant):
    """Steps the MJCF as written, true mass and damping included.

    MuJoCo answers a non-finite (or huge) position, velocity or acceleration by resetting
    the simulation to the model's reference pose, and a non-finite control by zeroing it,
    each time with only a warning counter: the loop would carry on from a teleported state.
    :meth:`step` refuses a non-finite input before stepping and detects such a reset after
    it (the time no longer advances by ``dt``), raising :class:`~iclsafe.exceptions.FaultError`.

    Args:
        model: The compiled MJCF (this object keeps it; the controller works on its
            own nominal copy).
        uncertain_joints: The joints whose damping is a parameter, for :meth:`true_theta`.
        uncertain_bodies: Bodies whose inertial parameters are parameters (before the dampings), with the options of
            :class:`~iclsafe.dynamics.RigidBodyDynamics`; ``None``: the total mass is the first parameter.
    """

    def __init__(self, model: mujoco.MjModel, uncertain_joints: Sequence[str], uncertain_bodies: Mapping[str, str] | None = None) -> None:
        self.model = model
        self.uncertain_bodies = dict(uncertain_bodies or {})
        self._reference = {body: body_parameters(model, body) for body in self.uncertain_bodies}  # ("mass", "mass+com")
        for body in self.uncertain_bodies:
            if model.body_simple[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)]:
                raise ModelError(
                    f"body {body!r} is compiled as simple (its inertial frame is its own frame), and MuJoCo refuses to move "
                    f"its centre of mass at run time: declare it <body name=\"{body}\" simple=\"false\"> in the MJCF"
                )
        self.data = mujoco.MjData(model)
        self.dt = float(model.opt.timestep)
        self.uncertain_joints = tuple([uncertain_joints] if isinstance(uncertain_joints, str) else uncertain_joints)
        self._lo, self._hi = mjcf.input_limits(model)  # MuJoCo applies these as given (no force clipping inside)
        mujoco.mj_forward(model, self.data)
        self._pristine: mujoco.MjModel | None = None  # the model as given, once a truth change made a copy

    @property
    def time(self) -> float:
        return float(self.data.time)

    def reset(self, q: NDArray[np.float64], v: NDArray[np.float64]) -> None:
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        if q.shape != (self.model.nq,) or v.shape != (self.model.nv,):
            raise ConfigurationError(
                f"initial state must have q of shape ({self.model.nq},) and v of shape ({self.model.nv},), "
                f"got {q.shape} and {v.shape}"
            )
        if not (np.isfinite(q).all() and np.isfinite(v).all()):
            raise ConfigurationError(f"initial state must be finite, got q={q.tolist()} and v={v.tolist()}")
        if self._pristine is not None:  # undo truth changes of an earlier run: back to the model as given
            self.model.body_mass[:] = self._pristine.body_mass
            self.model.body_inertia[:] = self._pristine.body_inertia
            self.model.body_ipos[:] = self._pristine.body_ipos
            self.model.body_iquat[:] = self._pristine.body_iquat
            self.model.dof_damping[:] = self._pristine.dof_damping
            mujoco.mj_setConst(self.model, self.data)
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q
        self.data.qvel[:] = v
        mujoco.mj_forward(self.model, self.data)

    def state(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self.data.qpos.copy(), self.data.qvel.copy()

    def step(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        """Apply ``u`` (clipped to :func:`iclsafe.mjcf.input_limits`: ``ctrlrange`` and the force limits), shape ``(nu,)``, for one step.

        Raises:
            FaultError: ``u`` is not finite, or MuJoCo reset the simulation for a bad value.
            ModelError: A constraint force became active.
        """
        applied = np.minimum(np.maximum(u, self._lo), self._hi)
        if not math.isfinite(applied @ applied):
            raise FaultError(f"non-finite input u={np.asarray(u).tolist()} at t={self.data.time:.4f} s: the plant cannot apply it")
        self.data.ctrl[:] = applied
        start = self.data.time
        mujoco.mj_step(self.model, self.data)
        self.check_step(start)
        return applied

    def check_step(self, start: float) -> None:
        """The checks of a step from time ``start`` that MuJoCo has just taken (:meth:`step` makes them; a compiled
        run makes them too and calls this for the error when one fails).

        Raises:
            FaultError: MuJoCo reset the simulation for a bad value.
            ModelError: A constraint force became active.
        """
        expected = start + self.dt
        # A reset shows as time not advancing by dt (from t = 0 it would advance: look at the warnings then).
        if abs(self.data.time - expected) > 0.5 * self.dt or (start == 0.0 and self._bad_value_warnings()):
            bad = self._bad_value_warnings()
            raise FaultError(
                f"MuJoCo reset the simulation at t={expected - self.dt:.4f} s after a non-finite or huge state "
                f"({', '.join(bad) or 'bad value'}): the measured state would be the model's reference pose"
            )
        if self.data.nefc:
            raise ModelError(
                f"constraint forces became active at t={self.data.time:.4f} s ({'; '.join(active_constraints(self.model, self.data))}): "
                "they are outside the declared Euler-Lagrange form, so the ICL data would no longer be exact; "
                "keep the state away from them with barriers (joint_limit_barriers for a joint's range, a barrier on "
                "a geom's position or a keep-out capsule for a contact), or remove the limit"
            )

    def _bad_value_warnings(self) -> list[str]:
        return [w.name.removeprefix("mjWARN_") for w in BAD_VALUE_WARNINGS if self.data.warning[w].number]

    def set_true_parameter(self, index: int, value: float) -> None:
        """Index 0: the total mass (every body scaled, ``mj_setTotalmass``); ``j >= 1``: the damping of
        uncertain joint ``j - 1``. With uncertain bodies, the parameters of :meth:`true_theta`'s order instead
        (:meth:`set_true_parameters`). MuJoCo's cached derived quantities are refreshed with ``mj_setConst``.

        The model is this plant's own copy: the caller's model is never changed.
        """
        self.set_true_parameters([(index, value)])

    def set_true_parameters(self, changes: Sequence[tuple[int, float]]) -> None:
        """Several parameters at once, ``(index, value)`` pairs (:meth:`set_true_parameter`).

        Raises:
            ConfigurationError: A body's new parameters are not physically consistent (named with their values).
        """
        # The data stays the same object (a caller stepping, drawing or pushing it between steps keeps it, with what it
        # set: applied forces, mocap, activations); the model becomes this plant's own copy at the first change (same
        # sizes, so the data serves it). mj_setConst uses the data as scratch: everything is copied back after it.
        saved = copy.copy(self.data)
        if self._pristine is None:
            self._pristine = self.model
            self.model = copy.deepcopy(self.model)
        if self.uncertain_bodies:
            self._write_theta(changes)
        else:
            for index, value in changes:
                if int(index) == 0:
                    mujoco.mj_setTotalmass(self.model, float(value))
                else:
                    dof = mjcf.uncertain_dofs(self.model, self.uncertain_joints)[int(index) - 1]
                    self.model.dof_damping[dof] = float(value)
        mujoco.mj_setConst(self.model, self.data)  # (it leaves the data at qpos0: put everything back)
        mujoco.mj_copyData(self.data, self.model, saved)
        mujoco.mj_forward(self.model, self.data)

    def _write_theta(self, changes: Sequence[tuple[int, float]]) -> None:
        """The uncertain bodies' and joints' parameters with ``changes`` made, written into the model."""
        theta = self.true_theta()
        for index, value in changes:
            theta[int(index)] = float(value)
        col = 0
        bodies = []
        for body, option in self.uncertain_bodies.items():
            pi = self._reference[body].copy()
            if option == "full":
                pi = theta[col : col + 10]
            elif option == "mass+com":
                pi[:4] = theta[col : col + 4]
            else:
                pi = theta[col] * pi / pi[0]
            bodies.append((body, pi))
            col += OPTIONS[option]
        if len(bodies) > 1:  # every body checked before any is written
            scratch = copy.deepcopy(self.model)
            for body, pi in bodies:
                set_body_parameters(scratch, body, pi)
        for body, pi in bodies:
            set_body_parameters(self.model, body, pi)
        self.model.dof_damping[mjcf.uncertain_dofs(self.model, self.uncertain_joints)] = theta[col:]

    def true_theta(self) -> NDArray[np.float64]:
        if self.uncertain_bodies:
            return true_parameters(self.model, self.uncertain_bodies, self.uncertain_joints)
        return mjcf.true_parameters(self.model, self.uncertain_joints)
