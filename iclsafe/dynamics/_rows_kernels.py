"""Compiled kernels of the discrete-step rows (:mod:`iclsafe.dynamics.euler_lagrange_rows`,
:mod:`iclsafe.dynamics.regressor_rows`).

The rows' maths is written once, here, and derived in those modules' docstrings; the builders
call these kernels for every barrier set. The built-in barriers' formulas live beside their
classes (:class:`~iclsafe.barriers.CompiledBarrier`: ``half_plane.py``, ``parabola.py``,
``disk.py``, ...), and the kernels below call them by the barrier's ``kind`` through the dispatch
over the registered barriers (:mod:`iclsafe.barriers.dispatch`); any other
:class:`~iclsafe.barriers.Barrier` is evaluated through its own Python methods, called from here
(:mod:`iclsafe.barriers.python_calls`).
Compiled with :func:`iclsafe._jit.jit` on first use and cached on disk; with
``NUMBA_DISABLE_JIT=1`` the same code runs as plain Python (a test compares the two).

Barrier table: per row ``kind`` and ``params``, the barrier's parameters as one row of
``k + 1`` floats (:attr:`CompiledBarrier.params`). A row of kind :data:`~iclsafe.barriers.python_calls.PYTHON` (a barrier of
the user's own, in a set of built-in ones or alone) holds the barrier's handle as its first parameter,
and the kernels here call its Python methods through :mod:`iclsafe.barriers.python_calls` (the caller
then raises what they raised: :func:`~iclsafe.barriers.python_calls.raise_pending`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from .._borrow import borrow
from .._jit import inline_jit, jit
from .._linalg import bilinear, dot, mm, mv, mv_into, vm_into
from ..barriers.class_k import class_k_value
from ..barriers.coordinates import affine_bound, chain_bounds
from ..barriers.dispatch import barrier_gradient, barrier_value, derivative_bounds
from ..barriers.python_calls import PYTHON, python_bounds, python_linearisation, python_rows, python_value, python_values
from ..rows.compiled import RowArrays



# ---------------------------------------------------------- the rows' inputs
class StepModel(NamedTuple):
    """The nominal model of one step, as the rows read it (Euler-Lagrange form, section 2 of
    :mod:`~iclsafe.dynamics.euler_lagrange_rows`): ``Mbar`` ``(nv, nv)`` and ``cbar`` ``(nv,)``, the inertia and bias
    per unit of the scale parameter ``theta[0]``; ``f`` ``(nv,)`` the known generalised forces; ``q``, ``v`` ``(nv,)``
    the state of the last update; ``B`` ``(nv, m)`` the input map; ``fixed_inertia`` ``(nv, nv)`` the known inertia
    (armature); ``dofs`` (int64 ``(p - 1,)``) the joints whose damping ``theta[1 + j]`` is unknown; ``implicit`` 1.0
    when MuJoCo integrates that damping implicitly (else 0.0); ``dt`` the step [s]."""

    Mbar: np.ndarray
    cbar: np.ndarray
    f: np.ndarray
    q: np.ndarray
    v: np.ndarray
    B: np.ndarray
    fixed_inertia: np.ndarray
    dofs: np.ndarray
    implicit: float
    dt: float


class Reference(NamedTuple):
    """The step at the reference parameters, before the input (:func:`el_prepare`): the context's ``theta_ref`` and
    ``deviation`` ``(p,)``; ``Mr_inv`` ``(nv, nv)`` = ``M_r^{-1}``; ``K`` ``(nv, m)`` = ``M_r^{-1} B``; ``a_b`` ``(nv,)``
    (``a_0 = K u + a_b``); ``N_ref`` ``(nv, nv)``; ``mu`` (``M_e(theta) >= mu M_r``); ``dual_e`` ``(nv,)`` =
    ``sqrt((M_r^{-1})_jj)``."""

    theta_ref: np.ndarray
    deviation: np.ndarray
    Mr_inv: np.ndarray
    K: np.ndarray
    a_b: np.ndarray
    N_ref: np.ndarray
    mu: float
    dual_e: np.ndarray


class Reach(NamedTuple):
    """Where the step ends under an input (:func:`el_step`, section 4): the acceleration ``a0`` and next configuration
    ``q1`` ``(nv,)`` at the reference parameters, ``X`` ``(nv, p)``, the bounds ``eta_M`` and ``eps_M`` and the
    per-joint bound ``delta`` ``(nv,)`` on how far the true next configuration is from ``q1``."""

    a0: np.ndarray
    q1: np.ndarray
    X: np.ndarray
    eta_M: float
    eps_M: float
    delta: np.ndarray


class Scales(NamedTuple):
    """The scalars :func:`inertia_remainder` reads: ``implicit`` and ``dt`` (:class:`StepModel`), ``s_ref`` =
    ``theta_ref[0]``, and ``eta_M``, ``eps_M`` (:class:`Reach`)."""

    implicit: float
    dt: float
    s_ref: float
    eta_M: float
    eps_M: float


class RowTable(NamedTuple):
    """Every barrier set of a builder as tables (see "every set in one call" below): per row its ``kind`` (int64
    ``(n,)``) and ``params`` ``(n, width)``, its lifting gain ``lift`` and class-K function (``gamma_kind``,
    ``gamma_gain``) ``(n,)``; per set a row of ``set_table`` ``(sets, 7)`` and its chain's hinge and slide masks
    (bool ``(sets, nv)``)."""

    kind: np.ndarray
    params: np.ndarray
    set_table: np.ndarray
    hinge_masks: np.ndarray
    slide_masks: np.ndarray
    lift: np.ndarray
    gamma_kind: np.ndarray
    gamma_gain: np.ndarray


class Coordinates(NamedTuple):
    """Every set's coordinates, concatenated: ``ys`` ``(k,)`` and their Jacobian ``Js`` ``(k, nv)`` at the state of the
    last update, ``ys_prev`` one step back (the chains'), and ``ys1``, ``Js1`` at the next configuration (the chains';
    buffers written by MuJoCo's kinematics)."""

    ys: np.ndarray
    Js: np.ndarray
    ys_prev: np.ndarray
    ys1: np.ndarray
    Js1: np.ndarray


class RowsPrepare(NamedTuple):
    """:func:`affine_prepare`'s inputs (every coordinate affine): the table, its coordinates' buffers and the model."""

    table: RowTable
    coords: Coordinates
    model: StepModel


class RowsAt(NamedTuple):
    """:func:`affine_rows`' inputs after ``u``, for one step (:func:`affine_prepare`'s output): the model with this
    step's state, the reference step, the table, this step's coordinates, ``h`` and ``target`` ``(n,)``."""

    model: StepModel
    ref: Reference
    table: RowTable
    coords: Coordinates
    h: np.ndarray
    target: np.ndarray


@jit
def _mul(bound, size):  # type: ignore[no-untyped-def]
    """``bound * size`` with ``0 * inf = 0`` either way (a zero bound or a zero size bounds nothing)."""
    if bound == 0.0 or size == 0.0:
        return 0.0
    return bound * size


# ------------------------------------------------------------------ barriers
@jit
def set_values(kind, params, y, margin, out):  # type: ignore[no-untyped-def]
    """``h_i(y) + margin`` for every barrier of one set, into ``out`` (shape ``(d,)``)."""
    k = y.size
    for i in range(kind.size):
        if kind[i] == PYTHON:
            out[i] = python_value(params[i], y, k) + margin
        else:
            out[i] = barrier_value(kind[i], params[i], y, k) + margin


@jit
def set_linearisation(kind, params, y, J, margin, value, grad_q):  # type: ignore[no-untyped-def]
    """Value ``h_i(y) + margin`` (into ``value``) and configuration gradient ``J^T dh_i/dy``
    (into ``grad_q``, shape ``(d, nv)``) of every barrier of one set at the point ``y`` with Jacobian ``J``."""
    set_rows(kind, params, y, J, margin, 0.0, 0.0, False, value, grad_q, value)  # (curvature unwritten when not bounded)


@inline_jit
def set_rows(kind, params, y, J, margin, d1, d2, bounded, value, grad_q, curvature):  # type: ignore[no-untyped-def]
    """:func:`set_linearisation`, and with ``bounded`` :func:`set_curvature` for the path bounds ``d1``, ``d2`` into
    ``curvature``, in one pass over the set's barriers: a barrier of the user's own is called once per row (its value,
    gradient and, with ``bounded``, its derivative bounds in one call into Python)."""
    k = y.size
    g = np.zeros(k)
    g1, g2 = 0.0, 0.0
    for i in range(kind.size):
        if kind[i] == PYTHON:
            if bounded:
                h, g1, g2 = python_rows(params[i], y, k, d1, g)
            else:
                h = python_linearisation(params[i], y, k, g)
        else:
            h = barrier_value(kind[i], params[i], y, k)
            barrier_gradient(kind[i], params[i], y, k, g)
            if bounded:
                g1, g2, _ = derivative_bounds(kind[i], params[i], y, k, d1)
        value[i] = h + margin
        for j in range(J.shape[1]):
            acc = 0.0
            for a in range(k):
                acc += g[a] * J[a, j]
            grad_q[i, j] = acc
        if bounded:
            curvature[i] = curvature_bound(g1, g2, d1, d2)


@jit
def curvature_bound(g1, g2, d1, d2):  # type: ignore[no-untyped-def]
    """``min((G2 d1^2 + G1 d2)/2, 2 G1 d1)`` from a barrier's bounds ``G1``, ``G2`` on its gradient and Hessian over the
    ball of radius ``d1`` (see :func:`set_curvature`)."""
    return min(0.5 * (_mul(g2, d1 * d1) + _mul(g1, d2)), 2.0 * _mul(g1, d1))


@jit
def set_curvature(kind, params, y, d1, d2, out):  # type: ignore[no-untyped-def]
    """A bound on the second-order remainder ``|h(y(1)) - h(y) - dh(y)^T y'(0)|`` of every barrier of one
    set along a path ``y(tau)``, ``tau in [0, 1]``, from ``y`` with ``||y'|| <= d1`` and ``||y''|| <= d2``, into
    ``out``: ``min((G2 d1^2 + G1 d2)/2, 2 G1 d1)`` (Taylor, or twice the first order where the Hessian
    has no bound over the ball of radius ``d1``)."""
    k = y.size
    for i in range(kind.size):
        if kind[i] == PYTHON:
            g1, g2, _ = python_bounds(params[i], y, k, d1)
        else:
            g1, g2, _ = derivative_bounds(kind[i], params[i], y, k, d1)
        out[i] = curvature_bound(g1, g2, d1, d2)


# ------------------------------------------------------- targets (both forms)
@jit
def discrete_targets(psi, h, gamma_kind, gamma_gain, dt, capped, out):  # type: ignore[no-untyped-def]
    """The most ``psi`` may be after the step, per row: ``psi - dt gamma(psi)``, capped at 0 where
    ``psi <= 0``; with ``capped`` also at ``-h/dt`` (relative degree 2: keeps ``h <= 0`` after the step)."""
    for i in range(psi.size):
        p = psi[i]
        gamma = class_k_value(gamma_kind[i], gamma_gain[i], p)
        target = p - dt * gamma
        if p <= 0.0 and target > 0.0:
            target = 0.0
        if capped:
            limit = -h[i] / dt
            if limit < target or math.isnan(limit):
                target = limit
        out[i] = target


# ------------------------------------------------------------ Euler-Lagrange
@jit
def el_prepare(model, theta_ref, deviation, theta_lower):  # type: ignore[no-untyped-def]
    """Section 2 of :mod:`~iclsafe.dynamics.euler_lagrange_rows` for one step (:class:`StepModel`) and one parameter
    set (the context's ``theta_ref``, ``deviation``, ``theta_lower``): the :class:`Reference` step, with
    ``M_r^{-1}``, ``K = M_r^{-1} B``, ``a_b`` (so that ``a_0 = K u + a_b``), ``N_ref``, ``mu`` (``M_e(theta) >= mu M_r``)
    and ``||e_j||_* = sqrt((M_r^{-1})_jj``)."""
    Mbar, cbar, f, v, B, fixed_inertia = model.Mbar, model.cbar, model.f, model.v, model.B, model.fixed_inertia
    dofs, implicit, dt = model.dofs, model.implicit, model.dt
    nv = v.size
    s_ref = theta_ref[0]
    N_ref = fixed_inertia.copy()
    for j in range(dofs.size):
        N_ref[dofs[j], dofs[j]] += implicit * dt * theta_ref[1 + j]
    M_r = s_ref * Mbar + N_ref
    Mr_inv = np.linalg.inv(M_r)
    Mr_inv = 0.5 * (Mr_inv + Mr_inv.T)
    rhs = f - s_ref * cbar
    for j in range(dofs.size):
        rhs[dofs[j]] -= theta_ref[1 + j] * v[dofs[j]]
    K = mm(Mr_inv, B)
    a_b = mv(Mr_inv, rhs)
    dual_e = np.empty(nv)
    for j in range(nv):
        dual_e[j] = math.sqrt(max(Mr_inv[j, j], 0.0))
    mu = 1.0
    if any_positive(deviation):
        s_lo = theta_lower[0]
        mu = s_lo / s_ref
        for j in range(dofs.size):
            mu -= implicit * dt * max(theta_ref[1 + j] - max(theta_lower[1 + j], 0.0), 0.0) * Mr_inv[dofs[j], dofs[j]]
        if mu < 0.5:  # the exact value: the smallest eigenvalue of M_r^{-1/2} M_lo M_r^{-1/2}
            M_lo = s_lo * Mbar + fixed_inertia
            for j in range(dofs.size):
                M_lo[dofs[j], dofs[j]] += implicit * dt * max(theta_lower[1 + j], 0.0)
            C = np.linalg.cholesky(M_r)
            C_inv = np.linalg.inv(C)
            S = C_inv @ M_lo @ C_inv.T
            mu = max(mu, np.linalg.eigvalsh(0.5 * (S + S.T))[0])
    return Reference(theta_ref, deviation, Mr_inv, K, a_b, N_ref, mu, dual_e)


@jit
def el_step(u, model, ref):  # type: ignore[no-untyped-def]
    """The step at the reference parameters under ``u`` and how far the truth can be from it (section 4), for the
    :class:`StepModel` ``model`` and the :class:`Reference` ``ref``: the :class:`Reach` ``(a_0, q_1, X, eta_M, eps_M,
    delta)``: acceleration, next configuration, ``X = M_r^{-1} Phi`` (``(nv, p)``: the gap is ``eta = -X (theta -
    theta_ref)`` to first order), the bound ``eta_M`` on ``||eta||_M``, ``eps_M >= ||M_r^{-1/2} Delta_M M_r^{-1/2}||``
    and the per-joint bound ``delta`` on ``dt^2 |eta_j|`` (how far the true next configuration is from ``q_1``)."""
    q, v, dt, Mbar, cbar, dofs, implicit = model.q, model.v, model.dt, model.Mbar, model.cbar, model.dofs, model.implicit
    K, a_b, Mr_inv, deviation, mu, dual_e = ref.K, ref.a_b, ref.Mr_inv, ref.deviation, ref.mu, ref.dual_e
    s_ref = ref.theta_ref[0]
    nv = v.size
    p = 1 + dofs.size
    a0 = np.empty(nv)
    mv_into(K, u, a0)
    a0 += a_b  # a0 = K u + a_b
    q1 = np.empty(nv)
    for j in range(nv):
        q1[j] = q[j] + dt * (v[j] + dt * a0[j])
    X = np.zeros((nv, p))
    eta_M = 0.0
    eps_M = 0.0
    delta = np.zeros(nv)
    if any_positive(deviation):
        phi_s = np.empty(nv)
        mv_into(Mbar, a0, phi_s)
        phi_s += cbar  # phi_s = cbar + Mbar a0
        mv_into(Mr_inv, phi_s, X[:, 0])
        y_dual = deviation[0] * math.sqrt(max(bilinear(phi_s, Mr_inv, phi_s), 0.0))
        eps_M = deviation[0] / s_ref
        for j in range(dofs.size):
            dof = dofs[j]
            speed = v[dof] + implicit * dt * a0[dof]
            for i in range(nv):
                X[i, 1 + j] = Mr_inv[i, dof] * speed
            y_dual += deviation[1 + j] * abs(speed) * dual_e[dof]
            eps_M += implicit * dt * deviation[1 + j] * Mr_inv[dof, dof]
        eta_M = y_dual / mu
        for i in range(nv):
            first = 0.0
            for k in range(p):
                first += abs(X[i, k]) * deviation[k]
            delta[i] = dt * dt * (first + dual_e[i] * eps_M * eta_M)
    return Reach(a0, q1, X, eta_M, eps_M, delta)


@jit
def quadratic_max(A, radius):  # type: ignore[no-untyped-def]
    """An upper bound on ``x^T A x`` over the box ``|x_j| <= radius_j`` (``A`` square).

    With the diagonal clipped at 0 (``A_jj x_j^2 <= max(A_jj, 0) x_j^2``) the form is convex along every
    coordinate, so its maximum over the box is at a vertex: all ``2^p`` vertices up to ``p = 8``
    (:func:`vertex_max`), else the entry-wise bound ``sum_jk |A_jk| r_j r_k``.
    """
    p = radius.size
    return vertex_max(A, radius, np.empty((p, p)), np.empty(p))


@inline_jit
def vertex_max(A, radius, terms, signs):  # type: ignore[no-untyped-def]
    """:func:`quadratic_max` with its scratch: ``terms`` ``(p, p)`` and ``signs`` ``(p,)``, overwritten.

    Each vertex's value is the sum, in index order, of ``max(A_jj, 0) x_j x_j`` and ``A_jk x_j x_k`` (``k != j``).
    With ``x_j = s_j r_j`` (``s_j = +-1``) a term is ``s_j s_k (A_jk r_j) r_k``: a sign flip is exact in floating point,
    so the products ``(A_jk r_j) r_k`` are formed once (``terms``) and each vertex only adds them with its signs, the
    same numbers in the same order as multiplying them out at every vertex. ``x`` and ``-x`` give the same value
    (every term has two signs), so only the vertices with ``x_{p-1} = +r_{p-1}`` are visited.
    """
    p = radius.size
    if p > 8:
        out = 0.0
        for j in range(p):
            for k in range(p):
                out += abs(A[j, k]) * radius[j] * radius[k]
        return out
    _vertex_terms(A, radius, terms)
    best = 0.0
    if p == 0:
        return best
    for mask in range(1 << (p - 1), 1 << p):
        for j in range(p):
            signs[j] = 1.0 if (mask >> j) & 1 else -1.0
        value = 0.0
        for j in range(p):
            value += terms[j, j]
            for k in range(p):
                if k != j:
                    value += terms[j, k] if signs[j] == signs[k] else -terms[j, k]
        best = max(best, value)
    return best


@inline_jit
def _vertex_terms(A, radius, terms):  # type: ignore[no-untyped-def]
    """``terms[j, k] = (A_jk r_j) r_k`` off the diagonal and ``(max(A_jj, 0) r_j) r_j`` on it (:func:`vertex_max`)."""
    p = radius.size
    for j in range(p):
        for k in range(p):
            terms[j, k] = A[j, k] * radius[j] * radius[k] if k != j else max(A[j, j], 0.0) * radius[j] * radius[j]


class RemainderWork(NamedTuple):
    """Scratch of :func:`inertia_remainder`, made once per call of :func:`el_assemble` and overwritten per row:
    ``Nw``, ``n0`` ``(nv,)``, ``A``, ``terms`` ``(p, p)``, ``V`` ``(p, nv)``, ``signs`` ``(p,)``."""

    Nw: np.ndarray
    n0: np.ndarray
    A: np.ndarray
    terms: np.ndarray
    V: np.ndarray
    signs: np.ndarray


@jit
def remainder_work(nv, p):  # type: ignore[no-untyped-def]
    """A :class:`RemainderWork` for ``nv`` joints and ``p`` parameters."""
    buffer = np.empty(2 * nv + 2 * p * p + p * nv + p)  # (one allocation; the fields are views of it)
    Nw, n0 = buffer[:nv], buffer[nv : 2 * nv]
    A = buffer[2 * nv : 2 * nv + p * p].reshape((p, p))
    terms = buffer[2 * nv + p * p : 2 * nv + 2 * p * p].reshape((p, p))
    V = buffer[2 * nv + 2 * p * p : 2 * nv + 2 * p * p + p * nv].reshape((p, nv))
    return RemainderWork(Nw, n0, A, terms, V, buffer[2 * nv + 2 * p * p + p * nv :])


@jit
def inertia_remainder(w, N_ref, Mr_inv, Mbar_X_T, X, dofs, deviation, dual_e, scales, work):  # type: ignore[no-untyped-def]
    """An upper bound on ``-w^T Delta_N eta`` over the allowed parameters (section 4 of
    :mod:`~iclsafe.dynamics.euler_lagrange_rows`), from the step's :class:`Reference` (``N_ref``, ``Mr_inv``,
    ``deviation``, ``dual_e``), :class:`Reach` (``X``; ``Mbar_X_T`` = ``(Mbar X)^T``), the uncertain ``dofs`` and the
    :class:`Scales`: the quadratic form, maximised over the box of deviations; the cubic one, entry by entry; the rest,
    ``||Delta_N w||_* eps_M^2 eta_M``. ``work``: a :class:`RemainderWork` (overwritten).

    ``n_j = N_j w`` (``N_s = -N_ref / s_ref``, ``N_d_j = I dt e_j e_j^T``) has one entry for a damping, so the products
    ``n X`` and ``n M_r^{-1}`` are formed row by row without the zeros (the same sums, in the same order, as the
    dense product that skips zero entries)."""
    w, N_ref, Mr_inv, Mbar_X_T, X, dofs, deviation, dual_e = borrow((w, N_ref, Mr_inv, Mbar_X_T, X, dofs, deviation, dual_e))
    implicit, dt, s_ref, eta_M, eps_M = scales
    Nw, n0, A, terms, V, signs = borrow(work)
    _damping_products(w, N_ref, Mr_inv, X, dofs, implicit * dt, s_ref, Nw, n0, A, V)
    quad = vertex_max(A, deviation, terms, signs)
    cubic = _cubic(V, Mbar_X_T, X, dofs, deviation, implicit * dt)
    # the rest: ||Delta_N w||_* eps_M^2 ||eta||_M
    dual = (deviation[0] / s_ref) * math.sqrt(max(bilinear(Nw, Mr_inv, Nw), 0.0))
    for j in range(dofs.size):
        dof = dofs[j]
        dual += implicit * dt * deviation[1 + j] * abs(w[dof]) * dual_e[dof]
    return quad + cubic + _mul(dual * eps_M * eps_M, eta_M)


@inline_jit
def _damping_products(w, N_ref, Mr_inv, X, dofs, implicit_dt, s_ref, Nw, n0, A, V):  # type: ignore[no-untyped-def]
    """:func:`inertia_remainder`'s products into its scratch (:class:`RemainderWork`): ``Nw = N_ref w``,
    ``n_0 = -Nw / s_ref``, the symmetrised ``A = (n X + (n X)^T) / 2`` and ``V = n M_r^{-1}`` (row ``1 + j`` of ``n`` is
    ``implicit dt w_dof e_dof``). """
    nv = w.size
    p = X.shape[1]
    for i in range(nv):
        acc = 0.0
        for j in range(nv):
            acc += N_ref[i, j] * w[j]
        Nw[i] = acc
        n0[i] = -acc / s_ref
    vm_into(n0, X, A[0])
    vm_into(n0, Mr_inv, V[0])
    for j in range(dofs.size):
        dof = dofs[j]
        n_j = implicit_dt * w[dof]
        _single_row(n_j, X, dof, A, 1 + j)
        _single_row(n_j, Mr_inv, dof, V, 1 + j)
    for j in range(p):
        for k in range(j, p):
            half = 0.5 * (A[j, k] + A[k, j])
            A[j, k] = half
            A[k, j] = half


@inline_jit
def _single_row(x, M, source, out, target):  # type: ignore[no-untyped-def]
    """``out[target] = x M[source]``, the product of a row of ``n`` whose one entry ``x`` is in column ``source``
    (zeros where ``x`` is 0, as :func:`~iclsafe._linalg.mm`)."""
    for c in range(out.shape[1]):
        acc = 0.0
        if x != 0.0:
            acc += x * M[source, c]
        out[target, c] = acc


@jit
def _cubic(V, Mbar_X_T, X, dofs, deviation, implicit_dt):  # type: ignore[no-untyped-def]
    """The cubic term of :func:`inertia_remainder`: ``-w^T Delta_N z_1``, ``z_1 = M_r^{-1} Delta_M X x``, bounded
    entry by entry: ``sum_jlk |(M_r^{-1} n_j)^T M_l X_k| delta_j delta_l delta_k`` (``V = n M_r^{-1}``)."""
    p = V.shape[0]
    cubic = 0.0
    for j in range(p):
        if deviation[j] == 0.0:
            continue
        for k in range(p):
            if deviation[k] == 0.0:
                continue
            cubic += abs(dot(V[j], Mbar_X_T[k])) * deviation[j] * deviation[0] * deviation[k]
            for l in range(dofs.size):
                dof = dofs[l]
                cubic += implicit_dt * abs(V[j, dof] * X[dof, k]) * deviation[j] * deviation[1 + l] * deviation[k]
    return cubic


@jit
def any_positive(x):  # type: ignore[no-untyped-def]
    """Whether some entry of ``x`` is ``> 0`` (``np.any(x > 0.0)`` without the temporary mask)."""
    for j in range(x.size):
        if x[j] > 0.0:
            return True
    return False


@jit
def _assembly_terms(f, fixed_inertia, Mbar, a0, X):  # type: ignore[no-untyped-def]
    """``(f - fixed_inertia a0, (Mbar X)^T)`` for :func:`el_assemble` (the numbers of ``f - mv(fixed_inertia, a0)`` and
    ``mm(Mbar, X).T``)."""
    nv, p = X.shape
    base, Mbar_X_T = np.empty(nv), np.empty((p, nv))
    mv_into(fixed_inertia, a0, base)
    for j in range(nv):
        base[j] = f[j] - base[j]
    for i in range(nv):  # a row of Mbar X per column
        vm_into(Mbar[i], X, Mbar_X_T[:, i])
    return base, Mbar_X_T


@jit
def el_assemble(u, model, ref, reach, h, target, h1, grad1, curvature, lift):  # type: ignore[no-untyped-def]
    """The rows at the input ``u`` (section 3 of :mod:`~iclsafe.dynamics.euler_lagrange_rows`) for the step's
    :class:`StepModel`, :class:`Reference` and :class:`Reach` under ``u``: the
    :class:`~iclsafe.rows.compiled.RowArrays`. Per row: ``h`` and ``target`` now, ``h1`` and its configuration gradient ``grad1`` (``(d, nv)``) at the
    reference step's next configuration, the kinematic curvature bound ``curvature`` (see :func:`set_curvature`), the
    lifting gain ``lift``."""
    model, ref, reach, h, target, h1, grad1, curvature, lift = borrow((model, ref, reach, h, target, h1, grad1, curvature, lift))
    Mbar, cbar, f, _, v, B, fixed_inertia, dofs, implicit, dt = model
    theta_ref, deviation, Mr_inv, K, _, N_ref, _, dual_e = ref
    a0, X = reach.a0, reach.X
    scales = Scales(implicit, dt, theta_ref[0], reach.eta_M, reach.eps_M)
    n_rows, nv, m, p = h.size, v.size, u.size, 1 + dofs.size
    s_ref = theta_ref[0]
    s_hi = s_ref + deviation[0]
    known = not any_positive(deviation)
    a, phi, c = np.empty((n_rows, m)), np.empty((n_rows, p)), np.empty(n_rows)
    remainder, psi_next = np.zeros(n_rows), np.empty(n_rows)
    phi_u, c_u = np.zeros((n_rows, p, m)), np.zeros((n_rows, m))
    base, Mbar_X_T = _assembly_terms(f, fixed_inertia, Mbar, a0, X)
    Na0 = mv(N_ref, a0)
    NK = mm(N_ref, K)
    NfK = mm(fixed_inertia, K)
    w_t, work = np.empty(nv), remainder_work(nv, p)  # (scratch, overwritten per row)
    for i in range(n_rows):
        lam = lift[i]
        w1 = 1.0 + lam * dt
        g = grad1[i]
        mv_into(Mr_inv, g, w_t)
        w_t *= s_ref  # w_t = M_t^{-1} grad = s_ref M_r^{-1} grad (M_t = M_r / s_ref)
        F0 = (w1 * h1[i] - h[i]) / dt
        psi_next[i] = F0
        scale = w1 * dt
        for col in range(m):
            acc = 0.0
            for j in range(nv):
                acc += B[j, col] * w_t[j]
            a[i, col] = scale * acc
        phi[i, 0] = F0 - target[i] - scale * dot(g, a0) - scale * dot(w_t, cbar) + scale * dot(w_t, Na0) / s_ref
        for col in range(m):  # (F0 - scale g^T a0 does not move with u to first order)
            acc = 0.0
            acc_f = 0.0
            for j in range(nv):
                acc += NK[j, col] * w_t[j]
                acc_f += NfK[j, col] * w_t[j]
            phi_u[i, 0, col] = scale * acc / s_ref
            c_u[i, col] = -scale * acc_f
        for j in range(dofs.size):
            dof = dofs[j]
            phi[i, 1 + j] = -scale * w_t[dof] * (v[dof] + implicit * dt * a0[dof])
            for col in range(m):
                phi_u[i, 1 + j, col] = -scale * w_t[dof] * implicit * dt * K[dof, col]
        rem = 0.0
        if not known:
            rem = scale * inertia_remainder(w_t, N_ref, Mr_inv, Mbar_X_T, X, dofs, deviation, dual_e, scales, work)
            rem += _mul(s_hi * w1 / dt, curvature[i])
        remainder[i] = rem
        c[i] = scale * dot(w_t, base) + rem
    return RowArrays(a, phi, c, remainder, psi_next, phi_u, c_u)


# ------------------------------------------------------------- paper form
@jit
def regressor_assemble(u, h, target, h1, grad1, curvature, Y, g, theta_ref, dt):  # type: ignore[no-untyped-def]
    """The paper form's rows at the input ``u`` (:mod:`~iclsafe.dynamics.regressor_rows`):
    ``(a, phi, c, psi_next)``; ``curvature`` is the bound on the second-order remainder of each
    barrier over the parameters allowed (see :func:`set_curvature`)."""
    n_rows = h.size
    a = grad1 @ g
    phi = grad1 @ Y
    c = np.empty(n_rows)
    for i in range(n_rows):
        c[i] = (h1[i] - target[i] + curvature[i]) / dt - a[i] @ u - phi[i] @ theta_ref
    return a, phi, c, h1.copy()


# ------------------------------------------------ every set in one call
# The same helpers as above, looped over every barrier set of a builder whose barriers, class-K
# functions and coordinates are all built in (one call per step and per input instead of one per
# set). Set table per set: first row, last row + 1, first coordinate, dimension k, margin, chain
# (1.0/0.0), reach bound (chains).
@jit
def all_values(kind, params, set_table, ys, back, h, h_prev):  # type: ignore[no-untyped-def]
    """``h_i + margin`` of every row at the coordinates ``ys`` and at ``back`` (every set's, concatenated), into ``h``
    and ``h_prev``: per set the two points at once (a barrier of the user's own is called once for both)."""
    for s in range(set_table.shape[0]):
        r0, r1, y0, k = int(set_table[s, 0]), int(set_table[s, 1]), int(set_table[s, 2]), int(set_table[s, 3])
        margin, y, y_back = set_table[s, 4], ys[y0 : y0 + k], back[y0 : y0 + k]
        for i in range(r0, r1):
            if kind[i] == PYTHON:
                value, value_back = python_values(params[i], y, y_back, k)
            else:
                value, value_back = barrier_value(kind[i], params[i], y, k), barrier_value(kind[i], params[i], y_back, k)
            h[i], h_prev[i] = value + margin, value_back + margin


@inline_jit
def barrier_state(table, coords, v, dt, h, h_prev):  # type: ignore[no-untyped-def]
    """Section 1 for every set of the :class:`RowTable` at the state of the last update: ``(h, psi, target)``, from
    its :class:`Coordinates` (``coords.ys_prev`` holds the chains' coordinates one step back; an affine set's are
    ``y - dt J v``, computed here) and the velocity ``v`` ``(nv,)``. ``h`` and ``h_prev`` (shape ``(n,)``) are written
    here."""
    kind, params, set_table, lift = table.kind, table.params, table.set_table, table.lift
    ys, Js = coords.ys, coords.Js
    n = kind.size
    back = coords.ys_prev.copy()
    for s in range(set_table.shape[0]):
        if set_table[s, 5] < 0.5:
            y0, k = int(set_table[s, 2]), int(set_table[s, 3])
            back[y0 : y0 + k] = ys[y0 : y0 + k] - dt * mv(Js[y0 : y0 + k], v)
    all_values(kind, params, set_table, ys, back, h, h_prev)
    psi = (h - h_prev) / dt + lift * h
    target = np.empty(n)
    discrete_targets(psi, h, table.gamma_kind, table.gamma_gain, dt, True, target)
    return h, psi, target


@jit
def all_prepare(table, coords, model, theta_ref, deviation, theta_lower, h, h_prev):  # type: ignore[no-untyped-def]
    """One step's rows before the input (sections 1-2) for the :class:`RowTable`, its :class:`Coordinates` and the
    :class:`StepModel`: ``(h, psi, target, ref)``, ``ref`` the :class:`Reference` step (:func:`barrier_state`, then
    :func:`el_prepare`). ``h`` and ``h_prev`` (shape ``(n,)``) are written here."""
    h, psi, target = barrier_state(table, coords, model.v, model.dt, h, h_prev)
    return h, psi, target, el_prepare(model, theta_ref, deviation, theta_lower)


@inline_jit
def next_barriers(q, q1, delta, known, table, coords, h1, grad1, curvature):  # type: ignore[no-untyped-def]
    """Every set's barriers at the next configuration ``q1`` ``(nv,)`` (from ``q``, the state of the last update): into
    ``h1``, ``grad1`` and, unless ``known``, ``curvature`` (shapes ``(n,)``, ``(n, nv)``, ``(n,)``; zeros when
    ``known``) for joint displacements of at most ``delta`` ``(nv,)`` about ``q1``. ``coords.ys1``, ``coords.Js1`` hold
    the chains' coordinates and Jacobians at ``q1``; an affine set's are computed here."""
    kind, params, set_table, hinge_masks, slide_masks = table.kind, table.params, table.set_table, table.hinge_masks, table.slide_masks
    ys, Js, ys1, Js1 = coords.ys, coords.Js, coords.ys1, coords.Js1
    if known:
        curvature[:] = 0.0
    dq = q1 - q
    for s in range(set_table.shape[0]):
        r0, r1, y0, k = int(set_table[s, 0]), int(set_table[s, 1]), int(set_table[s, 2]), int(set_table[s, 3])
        chain = set_table[s, 5] > 0.5
        if chain:
            y1 = ys1[y0 : y0 + k]
            J1 = np.ascontiguousarray(Js1[y0 : y0 + k])
        else:
            J1 = np.ascontiguousarray(Js[y0 : y0 + k])
            y1 = ys[y0 : y0 + k] + mv(J1, dq)
        d1, d2 = 0.0, 0.0
        if not known:
            if chain:
                d1, d2, _ = chain_bounds(set_table[s, 6], hinge_masks[s], slide_masks[s], delta, True)
            else:
                d1, d2 = affine_bound(J1, delta), 0.0
        set_rows(kind[r0:r1], params[r0:r1], y1, J1, set_table[s, 4], d1, d2, not known, h1[r0:r1], grad1[r0:r1], curvature[r0:r1])


@jit
def all_rows(u, model, ref, reach, table, coords, h1, grad1, curvature, h, target):  # type: ignore[no-untyped-def]
    """The rows at the input ``u`` (sections 2-4) for every set (:class:`~iclsafe.rows.compiled.RowArrays`), for
    the step's :class:`StepModel`, :class:`Reference`, :class:`Reach` under ``u``, :class:`RowTable` and
    :class:`Coordinates` (:func:`next_barriers` at ``reach.q1``, then :func:`el_assemble`). ``h1``, ``grad1`` and
    ``curvature`` (shapes ``(n,)``, ``(n, nv)``, ``(n,)``) are written here (``curvature`` is read only with unknown
    parameters)."""
    model, ref, reach, table, coords, h1, grad1, curvature, h, target = borrow((model, ref, reach, table, coords, h1, grad1, curvature, h,
                                                                                target))
    next_barriers(model.q, reach.q1, reach.delta, not any_positive(ref.deviation), table, coords, h1, grad1, curvature)
    return el_assemble(u, model, ref, reach, h, target, h1, grad1, curvature, table.lift)


@jit
def own_state(model):  # type: ignore[no-untyped-def]
    """``model`` with this step's own copies of the state ``q``, ``v`` (the dynamics' buffers are refilled at the next
    update); the other arrays are shared."""
    return StepModel(model.Mbar, model.cbar, model.f, model.q.copy(), model.v.copy(), model.B, model.fixed_inertia, model.dofs,
                     model.implicit, model.dt)


@jit
def own_coordinates(coords):  # type: ignore[no-untyped-def]
    """``coords`` with this step's own copies of ``ys``, ``Js`` (the table's buffers are refilled at the next update)."""
    return Coordinates(coords.ys.copy(), coords.Js.copy(), coords.ys_prev, coords.ys1, coords.Js1)


@inline_jit
def affine_rows(u, at):  # type: ignore[no-untyped-def]
    """:func:`el_step` then :func:`all_rows` in one call, for a table with no chain
    (every coordinate affine: the next configuration needs no MuJoCo kinematics between the two); ``at`` is the
    step's :class:`RowsAt`."""
    model, ref, table, coords, h, target = at
    reach = el_step(u, model, ref)
    n, nv = table.kind.size, model.v.size
    return all_rows(u, model, ref, reach, table, coords, np.empty(n), np.empty((n, nv)), np.zeros(n), h, target)


@jit
def affine_prepare(prepare, theta_ref, deviation, deviation_norm, theta_lower):  # type: ignore[no-untyped-def]
    """:func:`all_prepare` for a table with no chain (``prepare``: :class:`RowsPrepare`)
    and what :func:`affine_rows` needs after ``u``: ``(h, psi, target, ys, at)``, ``at`` the step's :class:`RowsAt`. The
    state ``q``, ``v`` and the coordinates ``ys``, ``Js`` of the last update are copied (:func:`own_state`,
    :func:`own_coordinates`). (``deviation_norm`` is not read: the form bounds the parameters coordinate by
    coordinate.)"""
    table, buffers, shared = prepare
    n = table.kind.size
    model, coords = own_state(shared), own_coordinates(buffers)
    h, psi, target, ref = all_prepare(table, buffers, model, theta_ref, deviation, theta_lower, np.empty(n), np.empty(n))
    return h, psi, target, coords.ys, RowsAt(model, ref, table, coords, h, target)
