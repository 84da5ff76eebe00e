"""What every MuJoCo-model form reads from its scratch data after an update: the state, the servos' terms and box,
and the kinematics its stages share."""

from __future__ import annotations

import warnings

import mujoco
import numpy as np
from numpy.typing import NDArray

from .. import mjcf
from ..barriers import Coordinates
from ..exceptions import UnlimitedInputWarning
from . import _dynamics_kernels as _DK
from .servo_box import ServoForceBox


class MujocoState:
    """The state of the last update of a MuJoCo form, its servos and the kinematics its stages share (a mixin).

    The form sets ``model`` and ``data`` (its nominal copy and scratch data), ``_qpos`` (``data.qpos``), ``_v``
    (the velocity of the last update), ``_dofs_int`` (the uncertain joints' dofs), ``_updates`` (incremented by each
    update) and ``_kinematics`` (an empty dict); :meth:`_read_actuation` sets the actuation and the static input box
    (``u_lower``, ``u_upper``), :meth:`_read_servos` the servos' terms and box, and the form's update calls
    :meth:`_update_servos` after MuJoCo's position and velocity stages.
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    _qpos: NDArray[np.float64]
    _v: NDArray[np.float64]
    _dofs_int: NDArray[np.int64]
    _updates: int
    _kinematics: dict[object, tuple[int, tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]]]
    u_lower: NDArray[np.float64]
    u_upper: NDArray[np.float64]
    _servo: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None
    _servo_box: ServoForceBox | None
    _state_box: tuple[NDArray[np.float64], NDArray[np.float64]]

    def _read_actuation(self, nominal: mujoco.MjModel) -> None:
        """``dt``, ``n_inputs``, ``n_equations``, ``input_names``, ``B`` (and its pseudo-inverse) and the input limits
        (``ctrlrange`` and the force limits folded in) of ``nominal``."""
        self.dt = float(nominal.opt.timestep)
        self.n_inputs = int(nominal.nu)
        self.n_equations = int(nominal.nv)
        self.input_names = tuple(mjcf.names(nominal, mujoco.mjtObj.mjOBJ_ACTUATOR, nominal.nu))
        self.B = mjcf.actuation_matrix(nominal)
        self._B_pinv = np.linalg.pinv(self.B)
        self.u_lower, self.u_upper = mjcf.input_limits(nominal)
        for name, lo, hi in zip(self.input_names, self.u_lower, self.u_upper):
            if not (np.isfinite(lo) and np.isfinite(hi)):
                warnings.warn(
                    f"actuator {name!r} has no ctrlrange [{lo:g}, {hi:g}]: the safety filter has no input box for it, and an "
                    "infeasible step's input may go relax_radius (1 + ||u_nom||_inf) from the nominal (give it ctrllimited=\"true\" "
                    "ctrlrange=\"lo hi\")", UnlimitedInputWarning, stacklevel=2,
                )

    def _read_servos(self, nominal: mujoco.MjModel) -> NDArray[np.float64]:
        """The servos of ``nominal`` (after :meth:`_read_actuation`): ``_servo``, their known force at ctrl 0 as
        ``(K, D, c)`` (:func:`~iclsafe.mjcf.servo_terms`; ``None`` without servos), ``_servo_box``, the
        force-limited ones' box (``None`` without), and ``_state_box``, the input box at the last update.

        Returns the part of the fixed inertia the servos add, ``(nv, nv)``: ``-dt D`` under implicitfast, which
        integrates a servo's velocity gain implicitly as it does a joint's damping, else zeros."""
        self._servo = mjcf.servo_terms(nominal) if mjcf.has_servos(nominal) else None
        force_box = ServoForceBox(nominal)
        self._servo_box = force_box if force_box.actuators.size else None
        self._state_box = (self.u_lower.copy(), self.u_upper.copy())
        implicit = int(nominal.opt.integrator) == int(mujoco.mjtIntegrator.mjINT_IMPLICITFAST)
        if self._servo is None or not implicit:
            return np.zeros((nominal.nv, nominal.nv))
        return -self.dt * self._servo[1]

    def _update_servos(self, known_force: NDArray[np.float64]) -> None:
        """After ``mj_fwdPosition`` and ``mj_fwdVelocity`` at the state ``(_qpos, _v)``: the servos' force at ctrl 0
        added to ``known_force`` ``(nv,)`` in place, and the force-limited servos' box narrowed into ``_state_box``."""
        if self._servo is not None:
            _DK.servo_force(*self._servo, self._qpos, self._v, known_force)
        if self._servo_box is not None:
            self._servo_box.narrow(self.data, self.u_lower, self.u_upper, *self._state_box)

    def input_box(self) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """The controls the plant applies without MuJoCo clipping a force, at the last update: ``(lower, upper)``
        ``(nu,)``, the static box with each force-limited servo's interval (:class:`~iclsafe.dynamics.servo_box.ServoForceBox`);
        ``None`` when the box does not move with the state (no force-limited servo)."""
        return self._state_box if self._servo_box is not None else None

    def kinematics(self, coordinates: Coordinates) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``(y, J, Jdot)`` of ``coordinates`` at the last :meth:`update` (``Jdot`` along ``v``), shapes ``(k,)``, ``(k, nv)``, ``(k, nv)``.

        Evaluated once per update and shared by every caller with the same
        :meth:`~iclsafe.barriers.Coordinates.share_key` (the controller and the barrier rows of
        one site): callers must not write to them; valid until the next update.
        """
        key = coordinates.share_key()
        hit = self._kinematics.get(key)
        if hit is not None and hit[0] == self._updates:
            return hit[1]
        y, J, Jdot = coordinates.evaluate(self.model, self.data)
        out = (y.copy(), J.copy(), Jdot.copy())
        self._kinematics[key] = (self._updates, out)
        return out

    @property
    def configuration(self) -> NDArray[np.float64]:
        """``q_k`` of the last :meth:`update`, shape ``(nq,)`` (a view)."""
        return self._qpos

    @property
    def uncertain_dofs(self) -> NDArray[np.int64]:
        """The dof of each uncertain joint, in the order of the damping parameters, shape ``(k,)``."""
        return self._dofs_int

    @property
    def velocity(self) -> NDArray[np.float64]:
        """``v_k`` of the last :meth:`update`, shape ``(nv,)`` (a view)."""
        return self._v

    def configuration_names(self) -> tuple[str, ...]:
        return tuple(mjcf.joint_names(self.model))

