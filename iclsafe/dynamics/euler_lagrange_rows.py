r"""Barrier rows that are sound for the discrete step MuJoCo simulates (design section 7).

Notation for one physics step ``k`` (step ``h``): ``q, v`` the measured state, ``a`` the
acceleration the step realises (:mod:`iclsafe.dynamics.euler_lagrange`),
``v' = v + h a``, ``q' = q + h v'``, and for one barrier ``H(q) = h(y(q))`` (plus a user margin,
default 0) with configuration gradient ``g = J^T dh`` and lifting gain ``lambda``:
``psi = g^T v + lambda H`` (the continuous lifted function, measured at every step).

**1. Along the step.** ``q(tau) = q + tau h v'``, ``phi(tau) = H(q(tau))``, ``kappa(tau) = phi''(tau)/h^2``
(``= v'^T Q(q(tau)) v'``, ``Q`` the configuration Hessian of ``H``). Taylor with integral
remainder gives exactly

.. math::
    \psi' &= (1+\lambda h)\,g^T v' + \lambda H + h\int_0^1 [1 + \lambda h(1-\tau)]\,\kappa(\tau)\,d\tau,\\
    (1+\lambda h)\,H' &= H + h\,\psi' - h^2 \int_0^1 \tau\,\kappa(\tau)\,d\tau .

**2. Invariance by induction.** With ``H <= 0`` and ``psi <= 0`` now, enforce
``psi' <= T := min(psi - h gamma(psi), 0, -H/h + h kappa_lo / 2)`` where ``kappa_lo <= kappa(tau)``
on the step: then ``psi' <= 0`` and, by the second identity, ``H' <= 0``. (For ``psi > 0``, after an
infeasible step, the cap at 0 is dropped so the row asks for a recovery rate instead.)
For barriers linear in ``q`` (half-planes on joint positions, on a point moved by slide
joints) ``kappa = 0`` and this is the exact discrete row of design section 7.

**3. Bounding the curvature.** ``kappa(0) = v^T Q v + 2h (Q v)^T a + h^2 a^T Q a``, with
``Q v = J^T d2h J v + Jdot^T dh`` and ``v^T Q v = (Jv)^T d2h (Jv) + dh^T Jdot v`` from MuJoCo. The
first two terms enter the row exactly (affine in ``a``). The rest is bounded:
``|h^2 a^T Q a| <= h^2 (G2 e1^2 + G1 e2) = E2`` with ``e_n`` the kinematic bounds of
:mod:`iclsafe.barriers.coordinates` for the rates ``|a|`` and ``G_n`` the barrier's
derivative bounds (:meth:`~iclsafe.barriers.Barrier.derivative_bounds`); for affine
coordinates ``Q = J^T d2h J`` is known, so the part at the reference acceleration
``a_ref`` is exact too and only ``a - a_ref`` is bounded. The change of ``kappa`` along the
step: ``|kappa(tau) - kappa(0)| <= tau F3 / h^2`` with
``F3 = G3 d1^3 + 3 G2 d1 d2 + G1 d3 >= |phi'''|`` (``d_n`` the kinematic bounds for the joint
displacements ``h (|v| + h |a|)``, ``G_n`` over the ball the point can reach). So

.. math::
    \psi' \le (1+\lambda h)\,g^T(v + h a) + \lambda H + h(1+\tfrac{\lambda h}{2})\,[v^TQv + 2h(Qv)^Ta + E_2]
             + (\tfrac12 + \tfrac{\lambda h}{6})\,F_3/h,

and ``psi' <= T`` becomes ``n^T a <= b`` with ``n = g + 2h (1 + lambda h/2) Q v / (1 + lambda h)``.

**4. Inertia that does not scale with the mass** (armature, implicit damping, known
damping): ``M_e(theta) = s Mbar + N(theta)``. Let ``Mt = M_e(theta_ref) / s_ref`` (known),
``w = Mt^{-1} n``. Exactly, ``s n^T a = w^T r(theta, u) - w^T Delta(theta) a`` with
``r = B u + f - s cbar - D(d) v`` and ``Delta(theta) = M_e(theta) - s Mt
= -(s - s_ref)/s_ref N(theta_ref) + I h D(d - d_ref)``, linear in ``theta - theta_ref``. Write
``a = a_ref + eta`` with ``a_ref`` the acceleration at ``(theta_ref, u_ref)``: the ``a_ref`` part is
linear in ``theta`` and enters ``phi`` exactly; the ``eta`` part is bounded by
``|Delta w|^T |eta|``. With ``M_r = M_e(theta_ref)`` and ``X = M_r^{-1} (M_e(theta) - M_r)``,
``(I + X) eta = y``, ``y = M_r^{-1} [B (u - u_ref) - (s - s_ref)(cbar + Mbar a_ref) - D(d - d_ref)(v + I h a_ref)]``
is linear in the deviations, so ``|y| <= y_abs`` per dof exactly, and
``|eta_j| <= y_abs_j + (|X| 1)_j max(y_abs) / (1 - ||X||_inf)`` (``||X||_inf < 1`` when the mass
deviation is below ``s_ref``). With known parameters ``X = 0`` and ``eta = y``.
Multiplying ``n^T a <= b`` by ``s > 0`` then gives the row ``a_i^T u + phi_i^T theta + c_i <= 0``,
linear in ``theta`` and sound for every ``theta`` and ``u`` the :class:`~iclsafe.dynamics.BoundContext`
allows. With known parameters (``oracle``), no armature and explicit damping the inertia part
is exact; with linear barriers the curvature part vanishes: those rows are exact.
"""

from __future__ import annotations

import math

from typing import Any

from collections.abc import Sequence

import mujoco
import numpy as np
from numpy.typing import NDArray

from ..barriers import BarrierSet
from ..exceptions import ConfigurationError
from .euler_lagrange import EulerLagrangeDynamics
from .rows import BoundContext, ConstraintRows, RowBuilder


def discrete_target(psi: NDArray[np.float64], gamma_psi: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
    """``psi - dt gamma(psi)``, capped at 0 where ``psi <= 0``: the most ``psi`` may be after the step.

    With ``psi <= 0`` now the cap keeps ``psi <= 0`` next (forward invariance by induction,
    whatever ``dt gamma`` is); with ``psi > 0`` (after an infeasible step) it asks for the
    decay ``dt gamma(psi)`` instead.
    """
    target = psi - dt * gamma_psi
    return np.where(psi <= 0.0, np.minimum(target, 0.0), target)


class _SetPlan:
    """One barrier set's rows: buffers, and its barriers split into linear and curved ones."""

    def __init__(self, barrier_set: BarrierSet, start: int) -> None:
        d, k = len(barrier_set), barrier_set.barriers[0].dim
        self.barrier_set = barrier_set
        self.rows = slice(start, start + d)
        self.Gy = np.zeros((d, k))  # dh/dy per barrier
        self.Hy = np.zeros((d, k, k))  # d2h/dy2 per barrier
        self.h = np.zeros(d)
        self.curved = [(i, b, self.Gy[i], self.Hy[i]) for i, b in enumerate(barrier_set.barriers) if not b.linear]
        self.linear_rows: NDArray[np.int_] | None = None
        linear = [i for i, b in enumerate(barrier_set.barriers) if b.linear]
        if linear:
            origin = np.zeros(k)
            n0 = [barrier_set.barriers[i].evaluate_into(origin, self.Gy[i], self.Hy[i]) for i in linear]
            self.linear_rows = np.array(linear)
            self.N = self.Gy[linear].copy()
            self.n0 = np.array(n0)
            self.linear_g1 = np.linalg.norm(self.N, axis=1)


class EulerLagrangeRowBuilder(RowBuilder):
    """Discrete-step rows of barrier sets on a MuJoCo model (module docstring for the derivation).

    Args:
        dynamics: The model (its :meth:`~EulerLagrangeDynamics.update` is called by the loop).
        barrier_sets: The safe set; every set needs coordinates.
        compiled: Use the compiled kernels when every barrier, class-K function and coordinate
            of the sets is built in (``False``: always the NumPy reference).

    Raises:
        ConfigurationError: A set has no coordinates.
        ModelError: A coordinate names a site, body or joint the model does not have.
    """

    def __init__(self, dynamics: EulerLagrangeDynamics, barrier_sets: Sequence[BarrierSet], *, compiled: bool = True) -> None:
        plans = []
        start = 0
        for bset in barrier_sets:
            if bset.coordinates is None:
                raise ConfigurationError(
                    f"barrier set {list(bset.names)} has no coordinates; a MuJoCo model needs e.g. "
                    "SitePosition('site', 'xy') or JointPositions([...])"
                )
            bset.coordinates.bind(dynamics.model)
            plans.append(_SetPlan(bset, start))
            start += len(bset)
        self.dynamics = dynamics
        self.barrier_sets = tuple(barrier_sets)
        self._plans = plans
        self.names = tuple(n for s in barrier_sets for n in s.names)
        self.uncertified = tuple(b.name for s in barrier_sets for b in s.barriers if not b.linear and not b.certified)
        self._B_norms = np.linalg.norm(dynamics.B, axis=0)
        self._diag = np.diag_indices(dynamics.model.nv)
        self._chains = any(not s.coordinates.affine for s in barrier_sets)  # type: ignore[union-attr]
        self._dofs = dynamics.known.uncertain_dofs
        from ._rows_compiled import CompiledRows

        self._kernel: CompiledRows | None = CompiledRows.for_builder(self) if compiled else None

    @property
    def compiled(self) -> bool:
        """The rows go through the compiled kernels (every barrier, class-K function and coordinate built in)."""
        return self._kernel is not None

    def rows(self, context: BoundContext) -> ConstraintRows:
        """The rows at the last ``update`` for ``context``: compiled for built-in barriers, else :meth:`rows_reference`."""
        if self._kernel is None:
            return self.rows_reference(context)
        self._check(context)
        return self._kernel.rows(self, context)

    def _check(self, context: BoundContext) -> None:
        spread = context.u_spread
        if not math.isfinite(float(spread @ spread)):  # (finite sum of squares: every entry finite)
            raise ConfigurationError(
                f"the rows need a bounded set of inputs, got [{context.u_lower.tolist()}, {context.u_upper.tolist()}] "
                "(the safety filter's trust region gives one)"
            )
        s_lo = float(context.theta_lower[0])
        if not s_lo > 0.0:
            raise ConfigurationError(
                f"the mass must stay positive over the parameters the filter allows; got a lower bound {s_lo!r} (use a Box Theta with mass > 0)"
            )

    def rows_reference(self, context: BoundContext) -> ConstraintRows:
        """The rows in plain NumPy: the reference the compiled path is tested against, and the path for
        barriers, class-K functions or coordinates of your own."""
        dyn = self.dynamics
        h, I = dyn.dt, dyn.implicit
        model, data = dyn.model, dyn.data
        Mbar, cbar, f, v = dyn.Mbar, dyn.cbar, dyn.f_known, dyn.velocity
        dofs = self._dofs
        theta_ref = context.theta_ref
        s_ref = float(theta_ref[0])
        s_lo = float(context.theta_lower[0])
        self._check(context)
        d_ref = dyn.damping(theta_ref)
        # Reference inertia Mt = M_e(theta_ref) / s_ref and the reference acceleration.
        N_ref = dyn.fixed_inertia.copy()
        N_ref[self._diag] += I * h * d_ref
        Mt_inv = np.linalg.inv(Mbar + N_ref / s_ref)
        r_ref = dyn.B @ context.u_ref + f - s_ref * cbar - d_ref * v
        a_ref = Mt_inv @ r_ref / s_ref
        # How far the realised acceleration can be from a_ref (section 4), per dof. With
        # M_r = M_e(theta_ref) and X = M_r^{-1} (M_e(theta) - M_r): (I + X) eta = y,
        # y = M_r^{-1} [B (u - u_ref) - (s - s_ref)(cbar + Mbar a_ref) - D(d - d_ref)(v + I h a_ref)],
        # linear in the deviations, so |y| <= y_abs exactly; then |eta| <= y_abs + |X| |eta|.
        ds, dd = float(context.deviation[0]), context.deviation[1:]
        v_star = v + I * h * a_ref
        Mr_inv = Mt_inv / s_ref
        y_abs = (
            _abs_product(Mr_inv @ dyn.B, context.u_spread)
            + ds * np.abs(Mr_inv @ (cbar + Mbar @ a_ref))
            + np.abs(Mr_inv[:, dofs] * v_star[dofs]) @ dd
        )
        X_abs = ds * np.abs(Mr_inv @ Mbar)
        X_abs[:, dofs] += I * h * np.abs(Mr_inv[:, dofs]) * dd
        spread_x = X_abs.sum(axis=1)
        x_norm = float(spread_x.max(initial=0.0))
        if x_norm < 0.5:
            eta_abs = y_abs + spread_x * (float(y_abs.max(initial=0.0)) / (1.0 - x_norm))  # |eta_j| <= eta_abs_j
        else:
            # Large deviations: ||eta|| <= ||rhs|| / lambda_min(M_lo), M_lo <= M_e(theta) for every allowed theta.
            theta_lo = np.maximum(context.theta_lower, 0.0)
            M_lo = s_lo * Mbar + dyn.fixed_inertia
            M_lo[self._diag] += I * h * dyn.damping(theta_lo)
            rhs = (
                float(self._B_norms @ context.u_spread)
                + ds * float(np.linalg.norm(cbar + Mbar @ a_ref)) + float(np.linalg.norm(dd * v_star[dofs]))
            )
            eta_abs = np.full(v.size, rhs / float(np.linalg.eigvalsh(M_lo)[0]))
            if x_norm < 1.0:
                eta_abs = np.minimum(eta_abs, y_abs + spread_x * (float(y_abs.max(initial=0.0)) / (1.0 - x_norm)))
        a_abs = np.abs(a_ref) + eta_abs
        delta = h * (np.abs(v) + h * a_abs)

        n_rows = self.n_rows
        n = np.empty((n_rows, v.size))
        b = np.empty(n_rows)
        h_all = np.empty(n_rows)
        psi_all = np.empty(n_rows)
        target_all = np.empty(n_rows)
        curvature = np.zeros(n_rows)
        points = []
        # Kinematics of every set at v, then the Jacobian derivatives along a_ref (MuJoCo's
        # Jdot is linear in the velocity it is computed for: one extra velocity pass).
        kinematics: list[list[Any]] = []  # [y, J, Jdot, Jdot a_ref or None] per barrier set
        for plan in self._plans:
            y, J, Jdot = plan.barrier_set.coordinates.evaluate(model, data)  # type: ignore[union-attr]
            kinematics.append([y.copy(), J.copy(), Jdot.copy(), None])
        if self._chains:
            qvel = data.qvel
            qvel[:] = a_ref
            mujoco.mj_comVel(model, data)
            for plan, kin in zip(self._plans, kinematics):
                if not plan.barrier_set.coordinates.affine:  # type: ignore[union-attr]
                    kin[3] = plan.barrier_set.coordinates.evaluate(model, data)[2].copy()  # type: ignore[union-attr]
            qvel[:] = v
            mujoco.mj_comVel(model, data)
        for plan, (y, J, Jdot, Jdot_a) in zip(self._plans, kinematics):
            bset = plan.barrier_set
            coords = bset.coordinates
            points.append(y)
            Hv = plan.h
            for i, barrier, g_row, H_row in plan.curved:
                Hv[i] = barrier.evaluate_into(y, g_row, H_row)
            if plan.linear_rows is not None:
                Hv[plan.linear_rows] = plan.N @ y + plan.n0
            Gy, Hy = plan.Gy, plan.Hy
            Hm = Hv + bset.margin if bset.margin else Hv
            lam = bset.lift_gain
            Jv, Jdv, Ja = J @ v, Jdot @ v, J @ a_ref
            g = Gy @ J
            psi = g @ v + lam * Hm
            # Q x = J^T d2h J x + Jdot(x)^T dh: along v, and along a_ref (exact parts of kappa(0)).
            Qv = (Hy @ Jv) @ J + Gy @ Jdot
            Qa = (Hy @ Ja) @ J + (Gy @ Jdot_a if Jdot_a is not None else 0.0)
            kappa = (Hy @ Jv) @ Jv + Gy @ Jdv
            # kappa(0) = v'Qv + 2h (Qv)'a + h^2 a'Qa with a = a_ref + eta:
            #          = [v'Qv - h^2 a_ref'Q a_ref] + 2h (Qv + h Q a_ref)'a + h^2 eta'Q eta.
            kappa = kappa - h * h * (Qa @ a_ref)
            Qv = Qv + h * Qa
            d1, d2, d3 = coords.kinematic_bounds(model, data, delta)  # type: ignore[union-attr]
            e1, e2, _ = coords.kinematic_bounds(model, data, eta_abs, over_step=False)  # type: ignore[union-attr]
            d = len(bset)
            G = np.zeros((d, 3))  # G1, G2, G3 over the reachable ball
            G0 = np.zeros((d, 2))  # G1, G2 at y
            if plan.linear_rows is not None:
                G[plan.linear_rows, 0] = plan.linear_g1
                G0[plan.linear_rows, 0] = plan.linear_g1
            for i, barrier, _, _ in plan.curved:
                G[i] = barrier.derivative_bounds(y, d1)
                G0[i] = barrier.derivative_bounds(y, 0.0)[:2]
            F3 = _mul(G[:, 2], d1**3) + 3.0 * _mul(G[:, 1], d1 * d2) + _mul(G[:, 0], d3)
            E2 = h * h * (_mul(G0[:, 1], e1 * e1) + _mul(G0[:, 0], e2))
            kappa_lo = kappa - 2.0 * h * (np.abs(Qv) @ a_abs) - E2 - F3 / (h * h)
            target = discrete_target(psi, bset.gamma(psi), h)
            with np.errstate(invalid="ignore"):
                target = np.minimum(target, -Hm / h + 0.5 * h * np.minimum(kappa_lo, 0.0))
            w1 = 1.0 + lam * h
            w2 = h * (1.0 + 0.5 * lam * h)
            extra = w2 * E2 + (0.5 + lam * h / 6.0) * F3 / h
            rows = plan.rows
            n[rows] = g + (2.0 * w2 / w1) * Qv
            b[rows] = (target - w1 * (g @ v) - lam * Hm - w2 * kappa - extra) / (h * w1)
            curvature[rows] = extra / (h * w1)
            h_all[rows] = Hv
            psi_all[rows] = psi
            target_all[rows] = target
        # Section 4: from n^T a <= b to a row in (u, theta).
        W = n @ Mt_inv  # w_i = Mt^{-1} n_i (Mt symmetric)
        NW = W @ N_ref  # (N_ref w_i)^T, N_ref symmetric
        c_N = NW @ a_ref
        p = 1 + dofs.size
        phi = np.empty((n_rows, p))
        phi[:, 0] = -(W @ cbar) - b + c_N / s_ref
        phi[:, 1:] = -W[:, dofs] * v_star[dofs]
        # |w^T Delta eta| <= |Delta w|^T |eta|, |Delta w| <= (ds / s_ref) |N_ref w| + I h dd |w_dofs|.
        delta_w = (ds / s_ref) * np.abs(NW)
        delta_w[:, dofs] += I * h * np.abs(W[:, dofs]) * dd
        remainder_inertia = _mul(delta_w, eta_abs).sum(axis=1)
        c = W @ f - c_N + I * h * (W[:, dofs] @ (d_ref[dofs] * a_ref[dofs])) + remainder_inertia
        y_all = points[0] if len(points) == 1 else np.concatenate(points)
        return ConstraintRows(
            a=W @ dyn.B, phi=phi, c=c, h=h_all, psi=psi_all, y=y_all, target=target_all,
            remainder=remainder_inertia + s_ref * curvature,
        )


def _abs_product(K: NDArray[np.float64], spread: NDArray[np.float64]) -> NDArray[np.float64]:
    """``|K| spread`` (the largest ``|K x|_j`` over ``|x| <= spread``), with ``0 * inf = 0`` (an input that reaches no dof does not count)."""
    used = spread > 0.0
    return np.abs(K[:, used]) @ spread[used]


def _mul(bound: NDArray[np.float64], size: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """``bound * size`` element-wise, with ``0 * inf = 0`` either way (a derivative that vanishes, or a
    displacement that does, bounds nothing: the remainder is 0)."""
    out = bound * size if np.isfinite(bound).all() and np.all(np.isfinite(size)) else None
    if out is None:
        with np.errstate(invalid="ignore"):
            out = np.where((bound == 0.0) | (np.asarray(size) == 0.0), 0.0, bound * size)
    return out
