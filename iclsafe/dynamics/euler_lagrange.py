r"""Euler-Lagrange form of a MuJoCo model, with an unknown mass scale and joint dampings.

.. math::  s\,(\bar M(q)\ddot q + \bar c(q,\dot q)) + D(d)\,\dot q = B u,
           \qquad \theta = [s, d_1, \dots, d_k].

The *nominal* model is the MJCF with every body mass and inertia divided by the total
mass (so ``s`` is the total mass in kg) and zero damping; ``Mbar``, ``cbar`` (Coriolis,
centrifugal and gravity) come from MuJoCo on that copy, ``B`` from the actuators.

**ICL data, exact in discrete time.** MuJoCo's Euler integrator treats joint damping
implicitly, so one step satisfies, to round-off,

.. math::  s(\bar M(q_k) a_k + \bar c(q_k, v_k)) + D v_{k+1} = B u_k, \quad a_k = (v_{k+1}-v_k)/h,

which, multiplied by ``h``, is the increment ``z_k = Y_k theta`` with
``Y_k = [Mbar (v_{k+1} - v_k) + h cbar,  h v_{k+1,j} e_j (damped joints)]`` and ``z_k = h B u_k``.

**Barrier rows (relative degree 2).** Each ``h_i(y(q))`` is lifted to
``psi_i = hdot_i + lambda h_i``; enforcing ``psidot_i <= -gamma(psi_i)`` keeps ``h_i <= 0``
(comparison lemma, given ``h_i, psi_i <= 0`` at the start). With ``dh = J^T dh/dy``,
``w = Mbar^{-1} dh`` and ``kappa = dh/dy^T Jdot qdot + (J qdot)^T d2h/dy2 (J qdot)``,
multiplying the condition by ``s > 0`` gives the row

.. math::
    a^T u + \phi^T\theta \le 0,\quad a = B^T w,\quad
    \phi_s = \kappa + \lambda\dot h + \gamma(\psi) - w^T\bar c,\quad
    \phi_{d_j} = -w_j \dot q_j .
"""

from __future__ import annotations

import copy
from collections.abc import Sequence

import mujoco
import numpy as np
from numpy.typing import NDArray

from .. import mjcf
from ..barriers import BarrierSet
from ..exceptions import ConfigurationError
from .dynamics import Dynamics
from .rows import ConstraintRows


class EulerLagrangeDynamics(Dynamics):
    """The controller's model of an MJCF: nominal inertia, actuation, declared unknowns.

    Args:
        model: The MJCF as compiled (the truth). Only its structure is kept: the
            nominal copy has total mass 1 and zero damping, and nothing here reads the
            true mass or damping afterwards.
        uncertain_joints: Joints whose viscous damping is unknown (a parameter each).

    Raises:
        ModelError: The model has a feature outside the declared form (see
            :func:`iclsafe.mjcf.check_supported`), or an uncertain joint does not exist.
    """

    def __init__(self, model: mujoco.MjModel, uncertain_joints: Sequence[str]) -> None:
        if isinstance(uncertain_joints, str):
            uncertain_joints = [uncertain_joints]
        mjcf.check_supported(model, uncertain_joints)
        nominal = copy.deepcopy(model)
        mujoco.mj_setTotalmass(nominal, 1.0)
        nominal.dof_damping[:] = 0.0
        data = mujoco.MjData(nominal)
        mujoco.mj_setConst(nominal, data)  # refresh cached inertia (dof_M0, subtree masses)
        self.model = nominal
        self.data = data
        self.uncertain_joints = tuple(uncertain_joints)
        self._dofs = mjcf.uncertain_dofs(nominal, uncertain_joints)
        self.theta_names = ("mass", *(f"damping_{j}" for j in self.uncertain_joints))
        self.dt = float(nominal.opt.timestep)
        self.n_inputs = int(nominal.nu)
        self.n_equations = int(nominal.nv)
        self.input_names = tuple(mjcf.names(nominal, mujoco.mjtObj.mjOBJ_ACTUATOR, nominal.nu))
        self.B = mjcf.actuation_matrix(nominal)
        self._B_pinv = np.linalg.pinv(self.B)
        self._hB = self.dt * self.B
        limited = nominal.actuator_ctrllimited.astype(bool)
        self.u_lower = np.where(limited, nominal.actuator_ctrlrange[:, 0], -np.inf)
        self.u_upper = np.where(limited, nominal.actuator_ctrlrange[:, 1], np.inf)
        self._implicit_damping = not (int(nominal.opt.disableflags) & int(mujoco.mjtDisableBit.mjDSBL_EULERDAMP))
        nv, p = nominal.nv, len(self.theta_names)
        self._v = np.zeros(nv)
        self._Y = np.zeros((nv, p))
        self._Mdv = np.zeros(nv)
        self._tau = np.zeros(nv)
        # E selects the damped dofs: D(d) qdot = (E d) * qdot.
        self._E = np.zeros((nv, p - 1))
        self._E[self._dofs, np.arange(p - 1)] = 1.0
        # MjData views, fetched once (each attribute access builds a new array object).
        self._qpos, self._qvel, self._bias = data.qpos, data.qvel, data.qfrc_bias

    # ----------------------------------------------------------------- state
    def update(self, q: NDArray[np.float64], v: NDArray[np.float64], t: float) -> None:
        self._qpos[:] = q
        self._qvel[:] = v
        self._v[:] = v
        mujoco.mj_fwdPosition(self.model, self.data)
        mujoco.mj_fwdVelocity(self.model, self.data)

    def configuration_names(self) -> tuple[str, ...]:
        return tuple(mjcf.joint_names(self.model))

    def mass_matrix(self) -> NDArray[np.float64]:
        """Dense ``Mbar(q)`` at the last update, shape ``(nv, nv)``."""
        M = np.zeros((self.model.nv, self.model.nv))
        mujoco.mj_fullM(self.model, self.data, M)
        return M

    def bias(self) -> NDArray[np.float64]:
        """``cbar(q, qdot)`` (Coriolis, centrifugal, gravity) at the last update, shape ``(nv,)``."""
        return self.data.qfrc_bias.copy()

    # ------------------------------------------------------------- controller
    def inverse_dynamics(self, command: NDArray[np.float64], theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """``u = B^+ (s (Mbar qddot + cbar) + D qdot)`` for commanded ``qddot``."""
        tau = self._tau
        mujoco.mj_mulM(self.model, self.data, tau, np.ascontiguousarray(command, dtype=float))
        tau += self._bias
        tau *= float(theta[0])
        tau += (self._E @ theta[1:]) * self._v
        return self._B_pinv @ tau

    # ------------------------------------------------------------------ rows
    def bind(self, barrier_sets: Sequence[BarrierSet]) -> None:
        """Check and bind the barrier sets' coordinates to this model (once, before a run)."""
        plans = []
        start = 0
        for bset in barrier_sets:
            if bset.coordinates is None:
                raise ConfigurationError(
                    f"barrier set {list(bset.names)} has no coordinates; a MuJoCo model needs e.g. "
                    "SitePosition('site', 'xy') or JointPositions([...])"
                )
            bset.coordinates.bind(self.model)
            plans.append(_RowPlan(bset, start))
            start += len(bset)
        self._plans = plans
        self._bound = barrier_sets
        self._n_rows = start

    def constraint_rows(self, barrier_sets: Sequence[BarrierSet]) -> ConstraintRows:
        if barrier_sets is not getattr(self, "_bound", None):
            self.bind(barrier_sets)
        m, d, v = self.model, self.data, self._v
        n = self._n_rows
        dh = np.empty((n, m.nv))
        h = np.empty(n)
        psi = np.empty(n)
        drift = np.empty(n)  # kappa + lambda hdot + gamma(psi)
        points = []
        for plan in self._plans:
            bset = plan.barrier_set
            y, J, Jdot_v = bset.coordinates.evaluate(m, d)  # type: ignore[union-attr]
            points.append(y.copy())
            hv = plan.h
            for i, barrier, g_row, H_row in plan.nonlinear:
                hv[i] = barrier.evaluate_into(y, g_row, H_row)
            if plan.linear_rows is not None:
                hv[plan.linear_rows] = plan.N @ y + plan.n0
            G = plan.G
            Jv = J @ v
            rows = plan.rows
            np.matmul(G, J, out=dh[rows])
            hdot = G @ Jv
            kappa = G @ Jdot_v
            if plan.nonlinear:
                kappa += (plan.H @ Jv) @ Jv
            lam = bset.lift_gain
            psi_set = hdot + lam * (hv + bset.margin if bset.margin else hv)
            psi[rows] = psi_set
            h[rows] = hv
            kappa += lam * hdot
            kappa += bset.gamma(psi_set)
            drift[rows] = kappa
        w = np.empty_like(dh)
        mujoco.mj_solveM(m, d, w, dh)
        phi = np.empty((n, len(self.theta_names)))
        phi[:, 0] = drift - w @ self._bias
        phi[:, 1:] = (w * -v) @ self._E
        y_all = points[0] if len(points) == 1 else np.concatenate(points)
        return ConstraintRows(a=w @ self.B, phi=phi, c=np.zeros(n), h=h, psi=psi, y=y_all)

    # ------------------------------------------------------------------- ICL
    def icl_increment(
        self, u: NDArray[np.float64], q_next: NDArray[np.float64], v_next: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        Y = self._Y
        mujoco.mj_mulM(self.model, self.data, self._Mdv, v_next - self._v)
        np.add(self._Mdv, self.dt * self._bias, out=Y[:, 0])
        np.multiply(self._E, (v_next if self._implicit_damping else self._v)[:, None], out=Y[:, 1:])
        Y[:, 1:] *= self.dt
        return Y, self._hB @ u


class _RowPlan:
    """Buffers of one barrier set, and its barriers split into linear and curved ones.

    Linear barriers (``h = n^T y + n0``) are evaluated together as ``N y + n0`` with their
    constant gradients written once; curved ones fill their rows of ``G`` and ``H``.
    """

    def __init__(self, barrier_set: BarrierSet, start: int) -> None:
        d, k = len(barrier_set), barrier_set.barriers[0].dim
        self.barrier_set = barrier_set
        self.rows = slice(start, start + d)
        self.G = np.zeros((d, k))
        self.H = np.zeros((d, k, k))
        self.h = np.zeros(d)
        self.nonlinear = [(i, b, self.G[i], self.H[i]) for i, b in enumerate(barrier_set.barriers) if not b.linear]
        linear = [i for i, b in enumerate(barrier_set.barriers) if b.linear]
        self.linear_rows: NDArray[np.int_] | None = None
        if linear:
            origin = np.zeros(k)
            n0 = [barrier_set.barriers[i].evaluate_into(origin, self.G[i], self.H[i]) for i in linear]
            self.linear_rows = np.array(linear)
            self.N = self.G[linear].copy()
            self.n0 = np.array(n0)
