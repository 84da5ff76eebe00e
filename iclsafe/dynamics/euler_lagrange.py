r"""Euler-Lagrange form of a MuJoCo model, with an unknown mass scale and joint dampings.

.. math::  (s\,\bar M(q) + A)\,\ddot q + s\,\bar c(q,\dot q) + D(d)\,\dot q = B u + f(q, \dot q),
           \qquad \theta = [s, d_1, \dots, d_k].

The *nominal* model is the MJCF with every body mass and inertia divided by the total
mass (so ``s`` is the total mass in kg), no armature and zero damping on the declared
uncertain joints; ``Mbar``, ``cbar`` (Coriolis, centrifugal and gravity) come from MuJoCo on
that copy, and so does ``f``, the passive force of the springs and dampers the MJCF declares
as known (:mod:`iclsafe.mjcf`). ``A`` (armature) and ``B`` (constant moment arms) are known.

**The step MuJoCo takes.** With implicit damping (``eulerdamp``, MuJoCo's default) the
Euler step solves, with ``D_all = D(d) + D_known``, ``I = 1`` (``I = 0`` with
``eulerdamp="disable"``) and ``h`` the step,

.. math::  M_e(\theta)\,a_k = B u_k + f_k - s\,\bar c_k - D(d) v_k,\qquad
           M_e(\theta) = s\bar M_k + A + I h D_{all},

then ``v_{k+1} = v_k + h a_k``, ``q_{k+1} = q_k + h v_{k+1}`` (``f_k`` already holds
``-D_known v_k``). The effective inertia ``M_e`` is affine in ``theta`` but not a multiple of
``Mbar``: this is what the discrete-step rows of
:class:`~iclsafe.dynamics.euler_lagrange_rows.EulerLagrangeRowBuilder` handle.

**ICL data, exact in discrete time.** Rearranged and multiplied by ``h``, one step is

.. math::  s(\bar M_k \Delta v + h\bar c_k) + h D(d)\,v_\ast = h(B u_k + f_k) - (A + I h D_{known})\Delta v,

``Delta v = v_{k+1} - v_k``, ``v_* = v_{k+1}`` (implicit) or ``v_k`` (explicit): the increment
``z_k = Y_k theta`` with ``Y_k = [Mbar Delta v + h cbar,  h v_*,j e_j]`` and ``z_k`` the right-hand
side, linear in ``theta`` and exact to round-off (tested against MuJoCo's ``mj_inverse`` with
``invdiscrete``).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import mujoco
import numpy as np
from numpy.typing import NDArray

from .. import mjcf
from ..barriers import BarrierSet
from . import _dynamics_kernels as _DK
from .dynamics import Dynamics
from .mujoco_state import MujocoState
from .euler_lagrange_rows import EulerLagrangeRowBuilder
from ..rows import RowBuilder


class EulerLagrangeDynamics(MujocoState, Dynamics):
    """The controller's model of an MJCF: nominal inertia, known terms, actuation, declared unknowns.

    Args:
        model: The MJCF as compiled (the truth). Only its structure and known terms are
            kept: the nominal copy has total mass 1, no armature and zero damping on the
            uncertain joints, and nothing here reads the true mass or those dampings.
        uncertain_joints: Joints whose viscous damping is unknown (a parameter each).

    Raises:
        ModelError: The model has features outside the declared form (all of them are
            listed, see :func:`iclsafe.mjcf.check_supported`), or an uncertain joint does not exist.
    """

    def __init__(self, model: mujoco.MjModel, uncertain_joints: Sequence[str]) -> None:
        if isinstance(uncertain_joints, str):
            uncertain_joints = [uncertain_joints]
        mjcf.check_supported(model, uncertain_joints)
        known = mjcf.known_terms(model, uncertain_joints)
        nominal = copy.deepcopy(model)
        mujoco.mj_setTotalmass(nominal, 1.0)
        nominal.dof_armature[:] = 0.0
        if nominal.ntendon:
            nominal.tendon_armature[:] = 0.0
        nominal.dof_damping[known.uncertain_dofs] = 0.0
        data = mujoco.MjData(nominal)
        mujoco.mj_setConst(nominal, data)  # refresh cached inertia (dof_M0, subtree masses)
        self.model = nominal
        self.data = data
        self.known = known
        self.uncertain_joints = tuple(uncertain_joints)
        self._dofs = known.uncertain_dofs
        self.theta_names = ("mass", *(f"damping_{j}" for j in self.uncertain_joints))
        self._read_actuation(nominal)
        self._hB = self.dt * self.B
        self.implicit = 1.0 if known.implicit_damping else 0.0
        nv, p = nominal.nv, len(self.theta_names)
        self._v = np.zeros(nv)
        self._Y = np.zeros((nv, p))
        self.Mbar = np.zeros((nv, nv))
        self.cbar = np.zeros(nv)
        self.f_known = np.zeros(nv)
        # The part of M_e that does not scale with s and is known: A + I h D_known, and - h D_servo under implicitfast
        # (servos, an actuator's affine bias: their force at ctrl 0 is a known force K q + D v + c, mjcf.servo_terms;
        # implicitfast integrates their velocity part implicitly, as it does the joints' damping).
        self.fixed_inertia = known.armature + self.implicit * self.dt * np.diag(known.damping) + self._read_servos(nominal)
        # MjData views, fetched once (each attribute access builds a new array object).
        self._qpos, self._qvel = data.qpos, data.qvel
        self._bias, self._passive = data.qfrc_bias, data.qfrc_passive
        self._dofs_int = np.asarray(self._dofs, dtype=np.int64)
        self._updates = 0
        self._kinematics: dict[object, tuple[int, tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]]] = {}

    # ----------------------------------------------------------------- state
    def update(self, q: NDArray[np.float64], v: NDArray[np.float64], t: float) -> None:
        self._qpos[:] = q
        self._qvel[:] = v
        self._v[:] = v
        mujoco.mj_fwdPosition(self.model, self.data)
        mujoco.mj_fwdVelocity(self.model, self.data)
        mujoco.mj_fullM(self.model, self.data, self.Mbar)
        self.cbar[:] = self._bias
        self.f_known[:] = self._passive
        self._update_servos(self.f_known)
        self._updates += 1

    def mass_matrix(self) -> NDArray[np.float64]:
        """Dense ``Mbar(q)`` at the last update, shape ``(nv, nv)`` (a copy)."""
        return self.Mbar.copy()

    def damping(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """``D(d)`` as a vector over the dofs for ``theta``, shape ``(nv,)`` (uncertain joints only)."""
        d = np.zeros(self.model.nv)
        d[self._dofs] = theta[1:]
        return d

    def effective_inertia(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """``M_e(theta) = s Mbar + A + I h (D(d) + D_known)``, the matrix MuJoCo's Euler step inverts, ``(nv, nv)``."""
        M = float(theta[0]) * self.Mbar + self.fixed_inertia
        M.flat[:: M.shape[0] + 1] += self.implicit * self.dt * self.damping(theta)
        return M

    # ------------------------------------------------------------- controller
    def inverse_dynamics(self, command: NDArray[np.float64], theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """``u = B^+ (M_e(theta) qddot + s cbar + D(d) qdot - f)``: the input whose Euler step realises ``qddot``.

        Compiled (:func:`._dynamics_kernels.inverse_dynamics`; ``tests/test_icl_identity.py`` checks it against
        MuJoCo's own step: the input realises the command).
        """
        return _DK.inverse_dynamics(
            np.asarray(theta, dtype=float), self.Mbar, self.fixed_inertia, self.implicit * self.dt, self._dofs_int,
            self.cbar, self._v, self.f_known, self._B_pinv, np.asarray(command, dtype=float),
        )

    # ------------------------------------------------------------------ rows
    def bind(self, barrier_sets: Sequence[BarrierSet], *, compiled: bool = True) -> RowBuilder:
        """Check the barrier sets against this model and return their row builder (once, before a run)."""
        return EulerLagrangeRowBuilder(self, barrier_sets, compiled=compiled)

    # ------------------------------------------------------------------- ICL
    def icl_increment(
        self, u: NDArray[np.float64], q_next: NDArray[np.float64], v_next: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """The data of the step just taken (:meth:`Dynamics.icl_increment`), compiled
        (:func:`._dynamics_kernels.icl_increment`; ``tests/test_icl_identity.py`` checks ``Y theta_true = z`` under
        MuJoCo's own step). ``Y`` is this dynamics' buffer, rewritten at the next call."""
        z = _DK.icl_increment(
            self._Y, self.Mbar, self.cbar, self.dt, self._v, np.asarray(v_next, dtype=float), bool(self.implicit),
            self._dofs_int, self._hB, np.asarray(u, dtype=float), self.f_known, self.fixed_inertia,
        )
        return self._Y, z
