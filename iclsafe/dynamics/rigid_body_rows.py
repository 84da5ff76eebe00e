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
``a = a_0 + eta`` has ``M_e(theta) eta = -Phi Delta``, ``Phi_j = C_j + M_j a_0``. From
``M_e^{-1} = M_r^{-1} - M_r^{-1} Delta_M M_e^{-1}``,

.. math::  g^T\eta = -w^T\Phi\,\Delta - (\Delta_M w)^T\eta, \qquad
           \psi' - T = F_0 - T - (1+\lambda dt)\,dt\,w^T\Phi\,\Delta - (1+\lambda dt)\,dt\,(\Delta_M w)^T\eta + (1+\lambda dt) R_2/dt,

``R_2 = H(q_0' + dt^2 eta) - H(q_0') - dt^2 g^T eta``. The row ``a^T u + phi^T theta + c <= 0`` keeps the first
three terms, ``a = (1+lambda dt) dt B^T w`` (``dF_0/du``), ``phi = -(1+lambda dt) dt Phi^T w`` and
``c = F_0 - T - a^T u_0 - phi^T theta_ref + remainder``; ``remainder`` bounds the last two for the true ``theta``,
which lies in the context's box ``|Delta_j| <= delta_j``.

**The metric.** Let ``F`` be a matrix the truth's effective inertia is never below, ``M_e(theta) >= F``. With
``|M_j|`` the matrix ``M_j`` with its eigenvalues made positive, ``Delta_j M_j <= delta_j |M_j|``, so every
``theta`` of the box has ``M_r - S <= M_e(theta) <= M_r + S = U``, ``S = sum_j delta_j |M_j|``. ``F`` is
whichever of ``(1 - eps_M) M_r`` (``eps_M = sum_j delta_j ||M_r^{-1/2} M_j M_r^{-1/2}||_2``), ``M_r - S`` (both
tend to ``M_r`` as the box shrinks) and ``M_e(floor)`` (:class:`~iclsafe.dynamics.RigidBodyDynamics`'s
``inertia_floor``, the body without its payload: a physically consistent payload adds a positive semi-definite
inertia) has the largest ``mu = lambda_min(M_r^{-1/2} F M_r^{-1/2})``. Then ``M_e^{-1} <= F^{-1}`` and,
writing ``||x||_F = sqrt(x^T F^{-1} x)``, the Cauchy-Schwarz inequality in the inner product of ``M_e^{-1}`` gives

- ``|(Delta_M w)^T eta| = |(Delta_M w)^T M_e^{-1} Phi Delta| <= max ||Delta_M w||_F * G``, with
  ``G = max ||Phi Delta||_F``: second order in ``delta``;
- the whole gap at once, ``|g^T eta| <= ||g||_F G`` (first order, but needing no first-order term: such a row has
  ``phi = 0``);
- the midpoint: with also ``M_e(theta) <= U``, ``U^{-1} <= M_e^{-1} <= F^{-1}``, so ``M_e^{-1} = N + E`` with
  ``N = (F^{-1} + U^{-1})/2`` and ``-A <= E <= A``, ``A = (F^{-1} - U^{-1})/2``; for such ``E``,
  ``|x^T E y| <= ||x||_A ||y||_A`` (``||x||_A = sqrt(x^T A x)``, ``A`` an inverse inertia as ``F^{-1}`` is in ``||.||_F``: ``A^{-1/2} E A^{-1/2}`` has norm at most 1). Hence
  ``g^T eta = -g^T N Phi Delta - g^T E Phi Delta``: the first term is linear in ``Delta`` and kept in ``phi``
  (``phi = -(1+lambda dt) dt Phi^T N g``), the second is at most ``||g||_A max ||Phi Delta||_A``. Its remainder is at
  most half the whole-gap bound (``A <= F^{-1}/2``), and it tends to the first-order row as the box shrinks
  (``N -> M_r^{-1}``, ``A -> 0``). Each row takes the least of the three (all sound);
- ``|R_2| <=`` the barrier's curvature bound (:meth:`~iclsafe.barriers.Barrier.derivative_bounds`) for joint
  displacements ``dt^2 |eta_k|``, with ``|eta_k| <= min(||e_k||_F G, sum_j |X_kj| delta_j + max ||Delta_M M_r^{-1}
  e_k||_F G, |N Phi|_k delta + ||e_k||_A max ||Phi Delta||_A)`` (``X = M_r^{-1} Phi``).

The maxima are over the box, at its vertices (the norm of a linear map of ``Delta`` is convex:
:func:`box_norm_max`, exact for up to 10 parameters, groups of 10 added beyond). The first-order row's remainder
vanishes quadratically with ``delta``: as the certificate shrinks ``icl`` tends to ``oracle``, where the row is
MuJoCo's step at ``u_0``. If no ``F`` is positive definite (no floor, ``eps_M >= 1`` and ``M_r - S`` indefinite) the allowed parameters
include inertias these bounds cannot tell from singular: every row's remainder is ``inf`` (the filter finds no
input and the fail-safe acts). ``phi`` and ``c`` move with ``u`` through ``a_0``:
``d phi_j/du = -(1+lambda dt) dt K^T M_j w`` (``K = M_r^{-1} B``; ``N g`` in place of ``w`` for a midpoint row, 0 for a
whole-gap row) and ``dc/du = -(d phi/du)^T theta_ref`` plus the remainder's slope through ``G`` and ``max ||Phi Delta||_A``
(``Phi Delta`` moves with ``u`` as ``(sum_j Delta_j M_j) K``, taken at each bound's maximising vertex:
:meth:`RigidBodyStepRows._gap_slopes`); the rest of it (the curvature term, ``g``'s motion) is left out of that model
(the filter checks every input it applies with the rows built there).

**How tight, measured** (the 7-joint arm at rest at its home pose, a 0-3 kg payload in a 10 cm box, dampings in
``[0, 2]``, the whole box allowed), against the largest true change of ``psi`` over the box's consistent
payloads: 2.4x (the table), 2.8x (the sphere), 1.4-4.5x (joints 1-6) and 14-15x (joint 7) above it (before the
midpoint bound: 2.6x, 4.0x, 1.7-9x, 22-23x). The rest of the gap is Cauchy-Schwarz over a box that also holds
inconsistent payloads: the payload's weight is a large torque on the joints near the base, and ``||.||_A`` cannot tell
how little of it reaches the wrist.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from typing import cast

import numpy as np
from numpy.typing import NDArray

from .._jit import jit
from ..barriers import BarrierSet
from ..exceptions import ConfigurationError
from .euler_lagrange_rows import EulerLagrangeRowBuilder, EulerLagrangeStepRows, _FusedTable
from .forms import RigidBodyForm
from ..rows import BoundContext, ConstraintRows, StepRows
from .vertex_rows import VertexStepRows


class RigidBodyRowBuilder(EulerLagrangeRowBuilder):
    """Discrete-step rows of barrier sets on a :class:`~iclsafe.dynamics.RigidBodyDynamics` (module docstring).

    The barrier sets, their coordinates and targets are handled as by :class:`EulerLagrangeRowBuilder`; the step's
    dependence on ``theta`` is the general affine one of this module (NumPy, one step at a time).
    """

    def __init__(self, dynamics: RigidBodyForm, barrier_sets: Sequence[BarrierSet], *, compiled: bool = True) -> None:
        super().__init__(dynamics, barrier_sets, compiled=compiled)  # type: ignore[arg-type]  # (its overrides read the rest)

    def _fused_table(self) -> "_FusedTable | None":
        return None  # the fused kernels are the total-mass form's

    def box_rows(self, context: BoundContext, level: int = 0) -> StepRows | None:
        """Where the dynamics know their payloads' consistent set (:attr:`~iclsafe.dynamics.RigidBodyDynamics.payload`):
        these rows over the pieces of the payload's mass, each piece's box holding only the payloads of that mass that
        lie in the context's box, at each damping vertex (a damping is a rank-one update of the effective inertia here
        as in :mod:`~iclsafe.dynamics.vertex_rows`, so the next configuration lies in the hull of the damping vertices'
        at every payload); ``level`` 1 cuts the pieces of missed barriers. ``None``: no payload set, known parameters,
        or above level 1. (A body's parameters enter as matrices of rank up to six, so they get no vertex argument:
        each piece keeps this form's own remainder, smaller on a narrower box.)"""
        if cast(RigidBodyForm, self.dynamics).payload is None or context.known or level not in (0, 1):
            return None
        rows = VertexStepRows(RigidBodyStepRows(self, context), context, refine=level == 1)
        return rows if rows.pieces else None  # (none: no consistent payload in the context's box)

    def row_scale(self, theta: NDArray[np.float64]) -> float:
        """These rows are ``psi' - target`` itself (module docstring)."""
        return 1.0

    def prepare(self, context: BoundContext) -> "RigidBodyStepRows":
        return RigidBodyStepRows(self, context)


def box_norm_max(Z: NDArray[np.float64], deviation: NDArray[np.float64]) -> NDArray[np.float64]:
    """An upper bound on ``max ||Z x||`` over the box ``|x_j| <= deviation_j``, for a stack of matrices ``Z``
    (shape ``(..., n, p)``; the result has shape ``(...)``).

    A norm of a linear map is convex, so its maximum over a box is at a vertex: every vertex of each group of at
    most 10 consecutive coordinates (``2^9`` up to sign, visited in Gray-code order so that each costs ``O(n)``),
    the groups' maxima added (the triangle inequality; exact for one group). Compiled (:func:`_box_norm_max`).
    """
    Z = np.asarray(Z, dtype=float)
    stack = np.ascontiguousarray(Z.reshape((-1,) + Z.shape[-2:]))
    return _box_norm_max(stack, np.ascontiguousarray(deviation, dtype=float)).reshape(Z.shape[:-2])


@jit
def _box_norm_max(Z, deviation):  # type: ignore[no-untyped-def]
    """:func:`box_norm_max` of ``Z`` of shape ``(b, n, p)``."""
    b, n, p = Z.shape
    out = np.zeros(b)
    value = np.empty(n)
    signs = np.ones(min(p, 10))
    best_signs = np.ones(min(p, 10))
    for s in range(b):
        total = 0.0
        for start in range(0, p, 10):
            total += math.sqrt(_group_walk(Z[s], deviation, start, min(start + 10, p), value, signs, best_signs))
        out[s] = total
    return out


@jit
def box_norm_vertices(Z, deviation):  # type: ignore[no-untyped-def]
    """The vertex of each group of :func:`box_norm_max` where ``||Z x||`` is largest, for ``Z`` of shape ``(n, p)``:
    ``x`` of shape ``(p,)`` with ``x_j = +-deviation_j`` (the groups' vertices side by side). The slope of the bound in
    anything ``Z`` moves with is the sum over the groups of ``(dZ x_g)^T Z x_g / ||Z x_g||`` there."""
    n, p = Z.shape
    x = deviation.copy()
    value = np.empty(n)
    signs = np.ones(min(p, 10))
    best_signs = np.ones(min(p, 10))
    for start in range(0, p, 10):
        stop = min(start + 10, p)
        _group_walk(Z, deviation, start, stop, value, signs, best_signs)
        for j in range(start, stop):
            x[j] = best_signs[j - start] * deviation[j]
    return x


@jit
def _group_walk(Z, deviation, start, stop, value, signs, best_signs):  # type: ignore[no-untyped-def]
    """The largest ``||Z x||^2`` over the vertices ``x_j = +-deviation_j``, ``start <= j < stop`` (``Z`` of shape
    ``(n, p)``, the other coordinates 0), with the signs of one vertex reaching it in ``best_signs[:stop - start]``:
    ``2^(k-1)`` vertices up to sign, in Gray-code order (one column per vertex). ``value``, ``signs``: scratch."""
    n = Z.shape[0]
    k = stop - start
    for i in range(n):  # the vertex x = +deviation
        acc = 0.0
        for j in range(start, stop):
            acc += Z[i, j] * deviation[j]
        value[i] = acc
    best = 0.0
    for i in range(n):
        best += value[i] * value[i]
    for m in range(k):
        signs[m] = 1.0
        best_signs[m] = 1.0
    for step in range(1, 1 << (k - 1)):  # Gray code over the group's other coordinates
        flip = 1
        while not (step & (1 << (flip - 1))):
            flip += 1
        j = start + flip
        signs[flip] = -signs[flip]
        change = 2.0 * signs[flip] * deviation[j]
        norm2 = 0.0
        for i in range(n):
            value[i] += change * Z[i, j]
            norm2 += value[i] * value[i]
        if norm2 > best:
            best = norm2
            for m in range(k):
                best_signs[m] = signs[m]
    return best


class RigidBodyStepRows(EulerLagrangeStepRows):
    """The rows of one step of a :class:`RigidBodyRowBuilder`, as functions of the input."""

    def __init__(self, builder: RigidBodyRowBuilder, context: BoundContext) -> None:
        self.builder = builder
        self._barrier_state()
        self._prepare(context)

    def with_context(self, context: BoundContext) -> "RigidBodyStepRows":
        """The same state's rows for another ``context`` (the barrier values now are shared, not recomputed)."""
        other = copy.copy(self)
        other._prepare(context)
        return other

    def _prepare(self, context: BoundContext) -> None:
        """Everything that depends on the context: the reference's factor, the inertia bounds, the buffers."""
        builder = self.builder
        dyn = cast(RigidBodyForm, builder.dynamics)  # (a RigidBodyRowBuilder's)
        nv = dyn.model.nv
        theta_ref, context, L = _reference_factor(dyn, context)
        self.context, self.known = context, context.known
        L_inv = np.linalg.inv(L)
        self._Mr_inv = L_inv.T @ L_inv
        self._K = self._Mr_inv @ dyn.B
        self._a_b = self._Mr_inv @ (dyn.f_0 - dyn.C_theta @ theta_ref)
        self._M_theta, self._C_theta = dyn.M_theta.copy(), dyn.C_theta.copy()
        self.eps_M, self.mu = 0.0, 1.0
        self._F_inv = L_inv  # F = the lower bound on the truth's effective inertia: ||x||_{F^-1} = ||F_inv x||
        if not self.known:
            self._inertia_bounds(dyn, theta_ref, np.asarray(context.deviation, dtype=float), np.asarray(L_inv, dtype=float))
        n = builder.n_rows
        self._h1 = np.empty(n)
        self._grad1 = np.empty((n, nv))
        self._curvature = np.zeros(n)

    def _inertia_bounds(self, dyn: RigidBodyForm, theta_ref: NDArray[np.float64], deviation: NDArray[np.float64], L_inv: NDArray[np.float64]) -> None:
        """``F <= M_e(theta) <= U`` for the allowed parameters (module docstring): ``eps_M``, ``mu`` and ``F``'s factor,
        and the midpoint ``N`` and ``A^{1/2}`` of ``[U^{-1}, F^{-1}]``. ``F`` is whichever of ``(1 - eps_M) M_r``,
        ``M_r - sum_j delta_j |M_j|`` and ``M_e(floor)`` has the largest ``mu``; ``U = M_r + sum_j delta_j |M_j|``
        (``|M_j|``: ``M_j`` with its eigenvalues made positive, so ``Delta_j M_j <= delta_j |M_j|``)."""
        M_theta = 0.5 * (self._M_theta + self._M_theta.transpose(0, 2, 1))
        scaled = L_inv @ M_theta @ L_inv.T  # (p, nv, nv): M_r^{-1/2} M_j M_r^{-1/2} up to a rotation
        self.eps_M = float(deviation @ np.abs(np.linalg.eigvalsh(scaled)).max(axis=1))
        values, vectors = np.linalg.eigh(M_theta)
        S = np.tensordot(deviation, np.einsum("jak,jk,jbk->jab", vectors, np.abs(values), vectors), axes=1)  # sum_j delta_j |M_j|
        M_r = dyn.effective_inertia(theta_ref)
        candidates: list[tuple[float, NDArray[np.float64] | None]] = [(1.0 - self.eps_M, None)]  # (mu, F), None: (1 - eps_M) M_r
        candidates.append((_lowest(L_inv, M_r - S), M_r - S))
        if dyn.inertia_floor is not None:  # M_e(theta_true) >= M_e(floor)
            floor = dyn.effective_inertia(dyn.inertia_floor)
            candidates.append((_lowest(L_inv, floor), floor))
        self.mu = 0.0
        for mu, F in sorted(candidates, key=lambda item: -item[0]):  # the largest mu that factors
            if mu <= 0.0:
                return
            try:
                self._F_inv = L_inv / np.sqrt(mu) if F is None else np.linalg.inv(_factor(F))
            except np.linalg.LinAlgError:  # positive definite only to round-off
                continue
            self.mu = mu
            break
        if self.mu <= 0.0:
            return
        F_inverse = self._F_inv.T @ self._F_inv
        U_inverse = np.linalg.inv(_factor(M_r + S))
        U_inverse = U_inverse.T @ U_inverse
        self._N = 0.5 * (F_inverse + U_inverse)
        values, vectors = np.linalg.eigh(0.5 * (F_inverse - U_inverse))
        self._A_half = (vectors * np.sqrt(np.maximum(values, 0.0))) @ vectors.T  # ||A_half x||^2 = x^T A x

    def at(self, u: NDArray[np.float64]) -> ConstraintRows:
        """The rows linearised at ``u`` (module docstring)."""
        return self.at_with_reach(u)[0]

    def at_with_reach(self, u: NDArray[np.float64]) -> tuple[ConstraintRows, NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`at`, with where the step can end: ``(rows, q_1, reach)``, ``q_1`` the next configuration under ``u`` at
        ``theta_ref`` and ``reach = dt^2 |eta|``'s bound per joint over the context's parameters (shape ``(nv,)`` each)."""
        builder, dyn, ctx = self.builder, self.builder.dynamics, self.context
        dt = dyn.dt
        u = np.ascontiguousarray(u, dtype=float)
        deviation = np.asarray(ctx.deviation, dtype=float)
        theta_ref = np.asarray(ctx.theta_ref, dtype=float)
        a0 = self._K @ u + self._a_b
        q1 = self.q + dt * (self.v + dt * a0)
        Phi = self._C_theta + (self._M_theta @ a0).T  # (nv, p)
        gain = (1.0 + builder._lift * dt) * dt  # (1 + lambda dt) dt, per row
        usable = self.known or self.mu > 0.0
        gap, gap_A, delta = self._displacements(Phi, deviation, usable)
        h1, grad1, curvature = self.barriers_at(q1, dt * dt * delta)
        W = grad1 @ self._Mr_inv  # (d, nv): w per row
        a = gain[:, None] * (W @ dyn.B)
        phi = -gain[:, None] * (W @ Phi)
        psi_next = ((1.0 + builder._lift * dt) * h1 - self.h) / dt
        phi_u = -gain[:, None, None] * (np.einsum("jab,ib->ija", self._M_theta, W) @ self._K)  # d phi_ij / du = -gain_i K^T M_j w_i
        remainder = np.zeros(self.h.size)
        if not self.known:
            remainder = np.full(self.h.size, np.inf)
            if usable:
                curved = (1.0 + builder._lift * dt) * curvature / dt
                remainder, on_gap, on_gap_A = self._remainders(grad1, W, Phi, phi, phi_u, gain, gap, gap_A, deviation)
                remainder = remainder + curved
        c = psi_next - self.target - a @ u - phi @ theta_ref + remainder
        c_u = -np.einsum("ijm,j->im", phi_u, theta_ref)
        if not self.known and usable and np.all(np.isfinite(remainder)):
            slope_gap, slope_gap_A = self._gap_slopes(Phi, deviation)
            c_u = c_u + np.outer(on_gap, slope_gap) + np.outer(on_gap_A, slope_gap_A)
        rows = ConstraintRows(
            a=a, phi=phi, c=c, h=self.h, psi=self.psi, y=self.y, target=self.target, remainder=remainder,
            psi_next=psi_next, phi_u=phi_u, c_u=c_u, u_lin=u,
        )
        return rows, q1, dt * dt * delta

    def _displacements(self, Phi: NDArray[np.float64], deviation: NDArray[np.float64], usable: bool) -> tuple[float, float, NDArray[np.float64]]:
        """``(gap, gap_A, |eta| bound)``: ``gap >= ||Phi Delta||_{F^-1}`` and ``gap_A >= ||Phi Delta||_A`` over the
        allowed parameters, and per joint a bound on ``|eta_k| = |e_k^T M_e^-1 Phi Delta|`` (shape ``(nv,)``; zeros
        for known parameters, ``inf`` where no bound is usable): the least of ``||e_k||_{F^-1} gap``, first order
        plus ``||Delta_M M_r^-1 e_k||_{F^-1} gap`` and ``|e_k^T N Phi Delta| + ||e_k||_A gap_A``."""
        nv = Phi.shape[0]
        if self.known:
            return 0.0, 0.0, np.zeros(nv)
        if not usable:
            return 0.0, 0.0, np.full(nv, np.inf)
        F_inv = self._F_inv
        gap = float(box_norm_max(F_inv @ Phi, deviation))
        gap_A = float(box_norm_max(self._A_half @ Phi, deviation))
        whole = np.linalg.norm(F_inv, axis=0) * gap
        columns = np.einsum("jab,bk->kja", self._M_theta, self._Mr_inv)  # (nv, p, nv): M_j M_r^-1 e_k
        first = np.abs(self._Mr_inv @ Phi) @ deviation + box_norm_max(np.einsum("ab,kjb->kaj", F_inv, columns), deviation) * gap
        middle = np.abs(self._N @ Phi) @ deviation + np.linalg.norm(self._A_half, axis=0) * gap_A
        return gap, gap_A, np.minimum(np.minimum(whole, first), middle)

    def _gap_slopes(self, Phi: NDArray[np.float64], deviation: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``d gap / du`` and ``d gap_A / du`` (shape ``(m,)`` each) of :meth:`_displacements`'s bounds, at their
        maximising vertices: ``Phi Delta`` moves with ``u`` as ``(sum_j Delta_j M_j) K``. The remainders are
        multiples of these gaps, so this is most of their slope in ``u``: the filter's model of the row (``c_u``) has
        it, and its answers land nearer where the rows built there accept them (soundness is the exact check's)."""
        slopes = []
        for metric in (self._F_inv, self._A_half):
            Z = np.ascontiguousarray(metric @ Phi)
            x = box_norm_vertices(Z, np.ascontiguousarray(deviation, dtype=float))
            slope = np.zeros(self._K.shape[1])
            for start in range(0, x.size, 10):
                group = slice(start, min(start + 10, x.size))
                value = Z[:, group] @ x[group]
                norm = float(np.linalg.norm(value))
                if norm > 0.0:
                    moves = metric @ np.tensordot(x[group], self._M_theta[group], axes=1) @ self._K  # d(Z x_g)/du
                    slope += moves.T @ value / norm
            slopes.append(slope)
        return slopes[0], slopes[1]

    def _remainders(
        self, grad1: NDArray[np.float64], W: NDArray[np.float64], Phi: NDArray[np.float64], phi: NDArray[np.float64],
        phi_u: NDArray[np.float64], gain: NDArray[np.float64], gap: float, gap_A: float, deviation: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Each row's remainder (without the curvature term) for the least of the three bounds of the module
        docstring, writing the chosen bound's ``phi`` and ``d phi / du`` into ``phi`` and ``phi_u`` (the first-order
        row's as given; zero for the whole gap; ``-gain N g`` terms for the midpoint); and what multiplies ``gap`` and
        ``gap_A`` in each chosen remainder (shape ``(d,)`` each, for :meth:`_gap_slopes`)."""
        F_inv = self._F_inv
        # first order at M_r: |(Delta_M w)^T eta| <= ||Delta_M w||_{F^-1} ||Phi Delta||_{F^-1}
        Mw = np.einsum("jab,ib->ija", self._M_theta, W)  # (d, p, nv): M_j w_i
        second = gain * box_norm_max(np.einsum("ab,ijb->iaj", F_inv, Mw), deviation) * gap
        # the whole gap: |g^T eta| <= ||g||_{F^-1} ||Phi Delta||_{F^-1}
        whole = gain * np.linalg.norm(grad1 @ F_inv.T, axis=1) * gap
        # the midpoint: |g^T eta| <= |g^T N Phi Delta| + ||g||_A ||Phi Delta||_A, the first term kept in phi
        NG = grad1 @ self._N  # (d, nv): N g per row
        phi_mid = -gain[:, None] * (NG @ Phi)
        mid = gain * np.linalg.norm(grad1 @ self._A_half, axis=1) * gap_A
        choice = np.argmin(np.stack([whole, np.abs(phi) @ deviation + second, np.abs(phi_mid) @ deviation + mid]), axis=0)
        with np.errstate(invalid="ignore", divide="ignore"):
            per_gap = np.where(gap > 0.0, np.choose(choice, [whole, second, 0.0 * whole]) / gap, 0.0)
            per_gap_A = np.where(gap_A > 0.0, np.where(choice == 2, mid, 0.0) / gap_A, 0.0)
        phi[choice == 0] = 0.0
        phi_u[choice == 0] = 0.0
        middle = choice == 2
        if middle.any():
            phi[middle] = phi_mid[middle]
            phi_u[middle] = -gain[middle, None, None] * (np.einsum("jab,ib->ija", self._M_theta, NG[middle]) @ self._K)
        return np.asarray(np.choose(choice, [whole, second, mid]), dtype=float), per_gap, per_gap_A


def _reference_factor(dyn: RigidBodyForm, context: BoundContext) -> tuple[NDArray[np.float64], BoundContext, NDArray[np.float64]]:
    """``theta_ref``, the context and the Cholesky factor of ``M_r = M_e(theta_ref)``. Where ``M_r`` is not positive
    definite (a reference on a face of a box that holds inconsistent parameters) and there is a floor: the first
    point of ``theta_ref + t (floor - theta_ref)``, ``t = 1/4, 1/2, 3/4, 1``, where it is, with every deviation widened
    by the move (``|theta - theta'| <= |theta - theta_ref| + |theta_ref - theta'|``: the rows stay sound).

    Raises:
        ConfigurationError: No such point (no floor, or none of them positive definite), naming ``theta_ref``.
    """
    theta_ref = np.asarray(context.theta_ref, dtype=float)
    try:
        return theta_ref, context, _factor(dyn.effective_inertia(theta_ref))
    except np.linalg.LinAlgError:
        pass
    if dyn.inertia_floor is not None:
        for t in (0.25, 0.5, 0.75, 1.0):
            moved = theta_ref + t * (dyn.inertia_floor - theta_ref)
            try:
                L = _factor(dyn.effective_inertia(moved))
            except np.linalg.LinAlgError:
                continue
            shift = np.abs(moved - theta_ref)
            deviation = np.asarray(context.deviation, dtype=float) + shift
            widened = BoundContext(
                moved, deviation, float(context.deviation_norm + np.linalg.norm(shift)), np.minimum(context.theta_lower, moved - deviation),
            )
            return moved, widened, L
    return theta_ref, context, _cholesky(dyn.effective_inertia(theta_ref), theta_ref)


def _lowest(L_inv: NDArray[np.float64], F: NDArray[np.float64]) -> float:
    """``mu = lambda_min(M_r^{-1/2} F M_r^{-1/2})`` (``L_inv``: the inverse Cholesky factor of ``M_r``)."""
    low = L_inv @ F @ L_inv.T
    return float(np.linalg.eigvalsh(0.5 * (low + low.T))[0])


def _factor(M: NDArray[np.float64]) -> NDArray[np.float64]:
    """The lower Cholesky factor of ``M`` (symmetrised); ``LinAlgError`` when it is not positive definite."""
    return np.asarray(np.linalg.cholesky(0.5 * (M + M.T)), dtype=float)


def _cholesky(M: NDArray[np.float64], theta: NDArray[np.float64]) -> NDArray[np.float64]:
    """The lower Cholesky factor of the effective inertia at ``theta``, or a one-line error naming ``theta``."""
    try:
        return _factor(M)
    except np.linalg.LinAlgError:
        raise ConfigurationError(
            f"the effective inertia at the parameters {np.asarray(theta).tolist()} is not positive definite; "
            "Theta and the inertia floor must hold physically meaningful parameters (positive masses and inertias)"
        ) from None
