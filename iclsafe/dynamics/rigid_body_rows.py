r"""Barrier rows for an effective inertia that is affine in the unknowns, exact for MuJoCo's step to first order
in ``theta - theta_ref`` and bounded beyond it.

The step (:mod:`iclsafe.dynamics.rigid_body`): ``M_e(theta) a = B u + f_0 - C theta`` with
``M_e(theta) = M_f + sum_j theta_j M_j``, then ``v' = v + dt a``, ``q' = q + dt v'``. Section 1 of
:mod:`iclsafe.dynamics.euler_lagrange_rows` (the discrete lifting ``psi`` and its target ``T``) holds as it is;
what differs is how the step depends on ``theta``.

**The reference step.** ``M_r = M_e(theta_ref)`` (``theta_ref`` of the :class:`~iclsafe.dynamics.BoundContext`),
``a_0 = M_r^{-1} (B u_0 + f_0 - C theta_ref)``, ``q_0' = q + dt (v + dt a_0)``, ``g = dH/dq (q_0')``,
``w = M_r^{-1} g`` and ``F_0 = ((1 + lambda dt) H(q_0') - H(q))/dt``, ``psi'`` under ``u_0`` and ``theta_ref``.

**The gap.** With ``Delta = theta - theta_ref`` and ``Delta_M = sum_j Delta_j M_j``, the true acceleration
``a = a_0 + eta`` has ``M_e(theta) eta = -Phi Delta``, ``Phi_j = C_j + M_j a_0``; so
``eta = -X Delta + rho`` with ``X = M_r^{-1} Phi`` and ``rho = -M_r^{-1} Delta_M eta``. The true next
configuration is ``q_0' + dt^2 eta`` and

.. math::  \psi' - T = F_0 - T - (1+\lambda dt)\,dt\,w^T\Phi\,\Delta + (1+\lambda dt)\,dt\,g^T\rho + (1+\lambda dt) R_2/dt,

``R_2 = H(q_0' + dt^2 eta) - H(q_0') - dt^2 g^T eta``. The row ``a^T u + phi^T theta + c <= 0`` keeps the first
three terms, ``a = (1+lambda dt) dt B^T w`` (``dF_0/du``), ``phi = -(1+lambda dt) dt Phi^T w`` and
``c = F_0 - T - a^T u_0 - phi^T theta_ref + remainder``, and ``remainder`` bounds the last two over every allowed
``theta`` (``|Delta_j| <= delta_j``, the context's deviation):

- in the norms ``||x||_M = sqrt(x^T M_r x)`` and ``||x||_* = sqrt(x^T M_r^{-1} x)``, with
  ``eps_M = sum_j delta_j ||M_r^{-1/2} M_j M_r^{-1/2}||_2 >= ||M_r^{-1/2} Delta_M M_r^{-1/2}||_2`` and
  ``mu = 1 - eps_M`` (so ``M_e(theta) >= mu M_r``; with an inertia floor, :class:`~iclsafe.dynamics.RigidBodyDynamics`'s
  ``inertia_floor``, ``mu`` is the larger of that and ``lambda_min(M_r^{-1/2} M_e(floor) M_r^{-1/2})``): ``mu ||eta||_M^2 <= eta^T M_e eta = -eta^T Phi Delta``
  gives ``||eta||_M <= eta_M := sum_j delta_j ||Phi_j||_* / mu``, and
  ``|g^T rho| = |w^T Delta_M eta| <= sum_j delta_j ||M_j w||_* eta_M`` (at most ``||w||_M eps_M eta_M``,
  ``||w||_M = sqrt(g^T w)``; the smaller is used);
- ``|R_2| <=`` the barrier's curvature bound (:meth:`~iclsafe.barriers.Barrier.derivative_bounds`) for joint
  displacements ``dt^2 |eta_k| <= dt^2 (sum_j |X_kj| delta_j + sqrt((M_r^{-1})_kk) eps_M eta_M)``.

Both vanish quadratically with ``delta``: as the certificate shrinks ``icl`` tends to ``oracle``, where the row is
MuJoCo's step at ``u_0``. The joint displacements are also at most ``dt^2 sqrt((M_r^{-1})_kk) eta_M``
(``|e_k^T eta| <= ||e_k||_* ||eta||_M``); the smaller of the two is used.

**Wide parameter sets.** Far from the truth (``robust``, or ``icl`` before it has learnt) ``eps_M`` can exceed 1 and
the first-order row is loose. A row may then keep the whole gap in its remainder instead: ``|g^T eta| <=
||g||_{M_e^{-1}} ||eta||_{M_e} <= ||g||_* ||Phi Delta||_* / mu = ||g||_* eta_M``, with ``phi = 0``. Each row takes the
smaller of the two over the context's deviations (``|phi|^T delta`` + its remainder, or that bound); both are sound.
If ``mu <= 0`` the allowed parameters include inertias this bound cannot tell from singular: every row's remainder
is ``inf`` (the filter finds no input and the fail-safe acts). ``phi`` and ``c``
move with ``u`` through ``a_0``: ``d phi_j/du = -(1+lambda dt) dt K^T M_j w`` (``K = M_r^{-1} B``) and
``dc/du = -(d phi/du)^T theta_ref``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..barriers import BarrierSet
from ..exceptions import ConfigurationError
from .euler_lagrange_rows import EulerLagrangeRowBuilder, EulerLagrangeStepRows, _FusedTable
from .rows import BoundContext, ConstraintRows

if TYPE_CHECKING:
    from .rigid_body import RigidBodyDynamics


class RigidBodyRowBuilder(EulerLagrangeRowBuilder):
    """Discrete-step rows of barrier sets on a :class:`~iclsafe.dynamics.RigidBodyDynamics` (module docstring).

    The barrier sets, their coordinates and targets are handled as by :class:`EulerLagrangeRowBuilder`; the step's
    dependence on ``theta`` is the general affine one of this module (NumPy, one step at a time).
    """

    def __init__(self, dynamics: "RigidBodyDynamics", barrier_sets: Sequence[BarrierSet], *, compiled: bool = True) -> None:
        super().__init__(dynamics, barrier_sets, compiled=compiled)  # type: ignore[arg-type]

    def _fused_table(self) -> "_FusedTable | None":
        return None  # the fused kernels are the total-mass form's

    def prepare(self, context: BoundContext) -> "RigidBodyStepRows":
        return RigidBodyStepRows(self, context)


class RigidBodyStepRows(EulerLagrangeStepRows):
    """The rows of one step of a :class:`RigidBodyRowBuilder`, as functions of the input."""

    def __init__(self, builder: RigidBodyRowBuilder, context: BoundContext) -> None:
        dyn: RigidBodyDynamics = builder.dynamics  # type: ignore[assignment]
        self.builder, self.context, self.known = builder, context, context.known
        self._barrier_state()
        nv = dyn.model.nv
        theta_ref = np.asarray(context.theta_ref, dtype=float)
        M_r = dyn.effective_inertia(theta_ref)
        try:
            L = np.linalg.cholesky(0.5 * (M_r + M_r.T))
        except np.linalg.LinAlgError:
            raise ConfigurationError(
                f"the effective inertia at the reference parameters {theta_ref.tolist()} is not positive definite; "
                "Theta must hold physically meaningful parameters (positive masses and inertias)"
            ) from None
        L_inv = np.linalg.inv(L)
        self._Mr_inv = L_inv.T @ L_inv
        self._L_inv = L_inv
        self._K = self._Mr_inv @ dyn.B
        self._a_b = self._Mr_inv @ (dyn.f_0 - dyn.C_theta @ theta_ref)
        self._dual_e = np.sqrt(np.maximum(np.diag(self._Mr_inv), 0.0))
        self._M_theta, self._C_theta = dyn.M_theta.copy(), dyn.C_theta.copy()
        self.eps_M, self.mu = 0.0, 1.0
        if not self.known:
            scaled = L_inv @ self._M_theta @ L_inv.T  # (p, nv, nv): M_r^{-1/2} M_j M_r^{-1/2} up to a rotation
            norms = np.abs(np.linalg.eigvalsh(0.5 * (scaled + scaled.transpose(0, 2, 1)))).max(axis=1)
            self.eps_M = float(np.asarray(context.deviation, dtype=float) @ norms)
            self.mu = 1.0 - self.eps_M
            if dyn.inertia_floor is not None:  # M_e(theta_true) >= M_e(floor) (the truth is the floor plus a payload)
                low = L_inv @ dyn.effective_inertia(dyn.inertia_floor) @ L_inv.T
                self.mu = max(self.mu, float(np.linalg.eigvalsh(0.5 * (low + low.T))[0]))
        n = builder.n_rows
        self._h1 = np.empty(n)
        self._grad1 = np.empty((n, nv))
        self._curvature = np.zeros(n)

    def at(self, u: NDArray[np.float64]) -> ConstraintRows:
        """The rows linearised at ``u`` (module docstring)."""
        builder, dyn, ctx = self.builder, self.builder.dynamics, self.context
        dt = dyn.dt
        u = np.ascontiguousarray(u, dtype=float)
        deviation = np.asarray(ctx.deviation, dtype=float)
        theta_ref = np.asarray(ctx.theta_ref, dtype=float)
        a0 = self._K @ u + self._a_b
        q1 = self.q + dt * (self.v + dt * a0)
        Phi = self._C_theta + (self._M_theta @ a0).T  # (nv, p)
        X = self._Mr_inv @ Phi
        gain = (1.0 + builder._lift * dt) * dt  # (1 + lambda dt) dt, per row
        eta_M = 0.0
        delta = np.zeros(q1.size)
        if not self.known:
            eta_M = float(deviation @ np.linalg.norm(self._L_inv @ Phi, axis=0)) / self.mu if self.mu > 0.0 else np.inf
            delta = dt * dt * self._dual_e * eta_M  # |eta_k| <= ||e_k||_* ||eta||_M
            delta = np.minimum(delta, dt * dt * (np.abs(X) @ deviation + self._dual_e * self.eps_M * eta_M))
        h1, grad1, curvature = self._barriers_at(q1, delta)
        W = grad1 @ self._Mr_inv  # (d, nv): w per row
        a = gain[:, None] * (W @ dyn.B)
        phi = -gain[:, None] * (W @ Phi)
        psi_next = ((1.0 + builder._lift * dt) * h1 - self.h) / dt
        Mw = np.einsum("jab,ib->ija", self._M_theta, W)  # (d, p, nv): M_j w_i
        phi_u = -gain[:, None, None] * (Mw @ self._K)  # d phi_ij / du = -gain_i K^T M_j w_i: (d, p, m)
        remainder = np.zeros(self.h.size)
        if not self.known:
            g_dual = np.sqrt(np.maximum(np.einsum("ij,ij->i", W, grad1), 0.0))  # ||g||_* = ||w||_M
            curved = (1.0 + builder._lift * dt) * curvature / dt
            # |w^T Delta_M eta| <= sum_j delta_j ||M_j w||_* ||eta||_M (<= ||w||_M eps_M eta_M)
            spread = np.linalg.norm(Mw @ self._L_inv.T, axis=2) @ deviation
            second = gain * np.minimum(spread, g_dual * self.eps_M) * eta_M + curved  # the first-order row's remainder
            whole = gain * g_dual * eta_M + curved if self.mu > 0.0 else np.full(self.h.size, np.inf)
            # |g^T eta| <= ||g||_* ||Phi Delta||_* / mu: a row with the whole gap in its remainder, where that is less
            whole_row = whole < np.abs(phi) @ deviation + second
            with np.errstate(invalid="ignore"):
                remainder = np.where(whole_row, whole, second)
            phi[whole_row] = 0.0
            phi_u[whole_row] = 0.0
        c = psi_next - self.target - a @ u - phi @ theta_ref + remainder
        c_u = -np.einsum("ijm,j->im", phi_u, theta_ref)
        return ConstraintRows(
            a=a, phi=phi, c=c, h=self.h, psi=self.psi, y=self.y, target=self.target, remainder=remainder,
            psi_next=psi_next, phi_u=phi_u, c_u=c_u, u_lin=u,
        )
