"""The rigid-body form's rows as compiled kernels (the mathematics is :mod:`iclsafe.dynamics.rigid_body_rows`' module
docstring; the names here are its symbols).

Three kernels make a step's rows, the same ones whichever way the barriers are evaluated:

- :func:`rigid_reference` ``(model, theta_ref, deviation, deviation_norm, theta_lower)``: everything that depends on the
  context and not on the input (the reference's factor, moved toward the inertia floor where it does not factor; the
  bounds ``F <= M_e(theta) <= U`` and the midpoint ``N``, ``A^{1/2}``): a :class:`RigidReference`;
- :func:`rigid_step` ``(u, model, ref)``: the step under ``u`` at the reference parameters and how far the truth can be
  from it (``gap``, ``gap_A``, the per-joint reach ``dt^2 |eta|``): a :class:`RigidReach`;
- :func:`rigid_assemble` ``(u, model, ref, reach, h, target, h1, grad1, curvature, lift)``: the rows at ``u`` from the
  barriers now and at the next configuration (:class:`~iclsafe.rows.compiled.RowArrays`).

Where every barrier set is fused (:class:`~iclsafe.dynamics.euler_lagrange_rows.EulerLagrangeRowBuilder`'s table),
:func:`rigid_prepare` and :func:`rigid_rows` add the barriers (MuJoCo's kinematics called from compiled code for the
chains) and are registered with the compiled row contract (:mod:`iclsafe.rows.compiled`): the safety filter's one-call
step then takes this form as it takes the others. Otherwise :class:`~iclsafe.dynamics.RigidBodyStepRows` evaluates the
barriers set by set in Python and calls the three kernels above.

Sizes: ``nv`` joints, ``m`` inputs, ``p`` parameters, ``d`` rows.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .._jit import jit
from .._linalg import mm, mv
from ..exceptions import ConfigurationError
from ..rows.compiled import RowArrays, register_compiled_rows
from ._chain_kernels import chains_at, chains_now
from ._rows_kernels import Coordinates, RowTable, any_positive, barrier_state, next_barriers, own_coordinates

NOT_FACTORED = (
    "the effective inertia is not positive definite at the filter's reference parameters, nor on the way from them to the "
    "inertia floor (or the dynamics have no floor); Theta and the inertia floor must hold physically meaningful parameters "
    "(positive masses and inertias)"
)
"""What :func:`rigid_prepare` raises with (compiled code names no value; the Python rows add ``theta_ref``)."""


class RigidModel(NamedTuple):
    """The nominal model of one step (:class:`~iclsafe.dynamics.RigidBodyDynamics` at its last update):
    ``M_e(theta) a = B u + f_0 - C theta`` with ``M_e(theta) = M_f + sum_j theta_j M_j``. ``M_f`` ``(nv, nv)``,
    ``M_theta`` ``(p, nv, nv)`` (the ``M_j``), ``C_theta`` ``(nv, p)``, ``f_0`` ``(nv,)``, the state ``q``, ``v``
    ``(nv,)``, ``B`` ``(nv, m)``, the inertia floor ``floor`` ``(p,)`` (read only where ``has_floor``) and the step
    ``dt`` [s]."""

    M_f: np.ndarray
    M_theta: np.ndarray
    C_theta: np.ndarray
    f_0: np.ndarray
    q: np.ndarray
    v: np.ndarray
    B: np.ndarray
    floor: np.ndarray
    has_floor: bool
    dt: float


class RigidReference(NamedTuple):
    """What the rows of one step assume, before the input (:func:`rigid_reference`): the context as the rows use it
    (``theta_ref``, ``deviation`` ``(p,)``, ``deviation_norm``, ``theta_lower`` ``(p,)``: the caller's, or moved toward
    the floor and widened by the move), ``known`` (no deviation), ``factored`` (``M_e(theta_ref)`` is positive definite;
    when it is not, nothing below is meaningful and the callers refuse the rows), ``Mr_inv`` ``(nv, nv)``, ``K`` =
    ``M_r^{-1} B`` ``(nv, m)``, ``a_b`` ``(nv,)`` (``a_0 = K u + a_b``), ``F_inv`` ``(nv, nv)`` (``||x||_{F^-1} =
    ||F_inv x||``), ``mu`` (``F >= mu M_r``'s ``mu``; ``<= 0``: no bound is usable), ``N`` and ``A_half`` ``(nv, nv)``
    (the midpoint of ``[U^-1, F^-1]`` and the square root of its half-width; read only where ``mu > 0``)."""

    theta_ref: np.ndarray
    deviation: np.ndarray
    deviation_norm: float
    theta_lower: np.ndarray
    known: bool
    factored: bool
    Mr_inv: np.ndarray
    K: np.ndarray
    a_b: np.ndarray
    F_inv: np.ndarray
    mu: float
    N: np.ndarray
    A_half: np.ndarray


class RigidReach(NamedTuple):
    """The step under one input (:func:`rigid_step`): ``a0`` and ``q1`` ``(nv,)`` at the reference parameters,
    ``Phi`` ``(nv, p)`` (``Phi_j = C_j + M_j a_0``), ``gap >= max ||Phi Delta||_{F^-1}``, ``gap_A >= max ||Phi
    Delta||_A``, the vertices ``x_gap``, ``x_gap_A`` ``(p,)`` where each group of the two reaches its maximum (for the
    gaps' slopes; zeros where there are no gaps) and ``reach`` ``(nv,)``, the per-joint bound on ``dt^2 |eta|`` (how far
    the true next configuration is from ``q1``; zeros for known parameters, ``inf`` where no bound is usable)."""

    a0: np.ndarray
    q1: np.ndarray
    Phi: np.ndarray
    gap: float
    gap_A: float
    x_gap: np.ndarray
    x_gap_A: np.ndarray
    reach: np.ndarray


# --------------------------------------------------------------------------- the box norm
@jit
def box_norm_stack(Z, deviation):  # type: ignore[no-untyped-def]
    """An upper bound on ``max ||Z_s x||`` over the box ``|x_j| <= deviation_j`` for each matrix of the stack ``Z``
    ``(b, n, p)``: shape ``(b,)`` (:func:`~iclsafe.dynamics.rigid_body_rows.box_norm_max`)."""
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
    """The vertex of each group of :func:`box_norm_stack` where ``||Z x||`` is largest, for ``Z`` of shape ``(n, p)``:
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
def box_norm_with_vertex(Z, deviation):  # type: ignore[no-untyped-def]
    """:func:`box_norm_stack` of one matrix ``Z`` ``(n, p)`` and :func:`box_norm_vertices`' vertex ``(p,)``, from one
    walk of each group: ``(bound, x)``."""
    n, p = Z.shape
    x = deviation.copy()
    value = np.empty(n)
    signs = np.ones(min(p, 10))
    best_signs = np.ones(min(p, 10))
    total = 0.0
    for start in range(0, p, 10):
        stop = min(start + 10, p)
        total += math.sqrt(_group_walk(Z, deviation, start, stop, value, signs, best_signs))
        for j in range(start, stop):
            x[j] = best_signs[j - start] * deviation[j]
    return total, x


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


# --------------------------------------------------------------------------- small dense helpers
@jit
def effective_inertia(model, theta):  # type: ignore[no-untyped-def]
    """``M_e(theta) = M_f + sum_j theta_j M_j`` ``(nv, nv)``."""
    M = model.M_f.copy()
    M_theta = model.M_theta
    for j in range(theta.size):
        t = theta[j]
        if t != 0.0:
            M += t * M_theta[j]
    return M


@jit
def cholesky_lower(M):  # type: ignore[no-untyped-def]
    """``(L, ok)``: the lower Cholesky factor of ``(M + M^T)/2`` and whether it exists (every pivot positive)."""
    n = M.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        d = 0.5 * (M[j, j] + M[j, j])
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return L, False
        L[j, j] = math.sqrt(d)
        for i in range(j + 1, n):
            s = 0.5 * (M[i, j] + M[j, i])
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / L[j, j]
    return L, True


@jit
def _lower_inverse(L):  # type: ignore[no-untyped-def]
    """``L^{-1}`` of a lower-triangular ``L`` with a positive diagonal (forward substitution)."""
    n = L.shape[0]
    out = np.zeros((n, n))
    for c in range(n):
        out[c, c] = 1.0 / L[c, c]
        for i in range(c + 1, n):
            s = 0.0
            for k in range(c, i):
                s -= L[i, k] * out[k, c]
            out[i, c] = s / L[i, i]
    return out


@jit
def _gram(A):  # type: ignore[no-untyped-def]
    """``A^T A``."""
    return mm(A.T.copy(), A)


@jit
def _lowest(L_inv, F):  # type: ignore[no-untyped-def]
    """``mu = lambda_min(M_r^{-1/2} F M_r^{-1/2})`` (``L_inv``: the inverse Cholesky factor of ``M_r``)."""
    low = mm(mm(L_inv, F), L_inv.T.copy())
    return np.linalg.eigvalsh(0.5 * (low + low.T))[0]


@jit
def _column_norms(A):  # type: ignore[no-untyped-def]
    """``||A e_k||`` for every column ``k``."""
    out = np.zeros(A.shape[1])
    for k in range(A.shape[1]):
        s = 0.0
        for i in range(A.shape[0]):
            s += A[i, k] * A[i, k]
        out[k] = math.sqrt(s)
    return out


@jit
def _row_norms(A):  # type: ignore[no-untyped-def]
    """``||e_i^T A||`` for every row ``i``."""
    out = np.zeros(A.shape[0])
    for i in range(A.shape[0]):
        s = 0.0
        for k in range(A.shape[1]):
            s += A[i, k] * A[i, k]
        out[i] = math.sqrt(s)
    return out


@jit
def _abs_dot(A, x):  # type: ignore[no-untyped-def]
    """``|A| x`` (``|A|`` elementwise)."""
    out = np.zeros(A.shape[0])
    for i in range(A.shape[0]):
        s = 0.0
        for j in range(A.shape[1]):
            s += abs(A[i, j]) * x[j]
        out[i] = s
    return out


@jit
def _products(M_theta, W):  # type: ignore[no-untyped-def]
    """``M_j w_i`` for every row ``w_i`` of ``W`` ``(d, nv)`` and parameter ``j``: shape ``(d, p, nv)``."""
    p, nv, _ = M_theta.shape
    d = W.shape[0]
    out = np.zeros((d, p, nv))
    for i in range(d):
        for j in range(p):
            for a in range(nv):
                s = 0.0
                for b in range(nv):
                    s += M_theta[j, a, b] * W[i, b]
                out[i, j, a] = s
    return out


@jit
def _metric_stack(metric, products):  # type: ignore[no-untyped-def]
    """``Z_s = metric @ products[s].T`` for a stack ``products`` ``(b, p, nv)``: shape ``(b, nv, p)``."""
    b, p, nv = products.shape
    out = np.zeros((b, metric.shape[0], p))
    for s in range(b):
        for a in range(metric.shape[0]):
            for j in range(p):
                acc = 0.0
                for c in range(nv):
                    acc += metric[a, c] * products[s, j, c]
                out[s, a, j] = acc
    return out


@jit
def _input_slopes(products, K, gain, out, rows):  # type: ignore[no-untyped-def]
    """``out[i, j] = -gain_i (M_j w_i)^T K`` for the rows ``i`` in ``rows``, from ``products`` (:func:`_products`)."""
    p, nv = products.shape[1], products.shape[2]
    m = K.shape[1]
    for i in rows:
        for j in range(p):
            for col in range(m):
                s = 0.0
                for a in range(nv):
                    s += products[i, j, a] * K[a, col]
                out[i, j, col] = -gain[i] * s


# --------------------------------------------------------------------------- the reference
@jit
def rigid_reference(model, theta_ref, deviation, deviation_norm, theta_lower):  # type: ignore[no-untyped-def]
    """The :class:`RigidReference` of one step for one context (``theta_ref``, ``deviation`` and ``theta_lower``
    ``(p,)``, ``deviation_norm``). Where ``M_r = M_e(theta_ref)`` is not positive definite and there is a floor, the
    first point of ``theta_ref + t (floor - theta_ref)``, ``t = 1/4, 1/2, 3/4, 1``, where it is, with every deviation
    widened by the move (``|theta - theta'| <= |theta - theta_ref| + |theta_ref - theta'|``: the rows stay sound)."""
    nv = model.v.size
    ref, dev, norm, lower = theta_ref.copy(), deviation.copy(), deviation_norm, theta_lower.copy()
    L, ok = cholesky_lower(effective_inertia(model, theta_ref))
    if not ok and model.has_floor:
        for t in (0.25, 0.5, 0.75, 1.0):
            moved = theta_ref + t * (model.floor - theta_ref)
            L, ok = cholesky_lower(effective_inertia(model, moved))
            if ok:
                shift = np.abs(moved - theta_ref)
                ref, dev = moved, deviation + shift
                norm = deviation_norm + math.sqrt(np.sum(shift * shift))
                lower = np.minimum(theta_lower, moved - dev)
                break
    known = norm <= 0.0 and not any_positive(dev)
    eye = np.eye(nv)
    if not ok:
        return RigidReference(ref, dev, norm, lower, known, False, eye, np.zeros(model.B.shape), np.zeros(nv), eye, 0.0, eye, eye)
    L_inv = _lower_inverse(L)
    Mr_inv = _gram(L_inv)
    K = mm(Mr_inv, model.B)
    a_b = mv(Mr_inv, model.f_0 - mv(model.C_theta, ref))
    if known:
        return RigidReference(ref, dev, norm, lower, known, True, Mr_inv, K, a_b, L_inv, 1.0, Mr_inv, np.zeros((nv, nv)))
    F_inv, mu, N, A_half = _inertia_bounds(model, ref, dev, L_inv)
    return RigidReference(ref, dev, norm, lower, known, True, Mr_inv, K, a_b, F_inv, mu, N, A_half)


@jit
def _inertia_bounds(model, theta_ref, deviation, L_inv):  # type: ignore[no-untyped-def]
    """``(F_inv, mu, N, A_half)`` for ``F <= M_e(theta) <= U`` over the allowed parameters: ``F`` whichever of
    ``(1 - eps_M) M_r``, ``M_r - S`` and ``M_e(floor)`` has the largest ``mu`` and factors, ``U = M_r + S``
    (:func:`_spread`); ``mu <= 0``: none of them is usable."""
    nv = L_inv.shape[0]
    S, eps_M = _spread(model, deviation, L_inv)
    M_r = effective_inertia(model, theta_ref)
    F_inv, mu = _lower_bound(model, M_r, S, eps_M, L_inv)
    if not mu > 0.0:
        return F_inv, 0.0, np.zeros((nv, nv)), np.zeros((nv, nv))
    F_inverse = _gram(F_inv)
    U_L, ok = cholesky_lower(M_r + S)
    if not ok:  # (M_r + S >= M_r factors unless something is not finite)
        return F_inv, 0.0, np.zeros((nv, nv)), np.zeros((nv, nv))
    U_inverse = _gram(_lower_inverse(U_L))
    N = 0.5 * (F_inverse + U_inverse)
    half = 0.5 * (F_inverse - U_inverse)
    values, vectors = np.linalg.eigh(0.5 * (half + half.T))
    return F_inv, mu, N, _matrix_function(vectors, np.sqrt(np.maximum(values, 0.0)))


@jit
def _matrix_function(vectors, values):  # type: ignore[no-untyped-def]
    """``V diag(values) V^T`` ``(n, n)``."""
    n = vectors.shape[0]
    out = np.zeros((n, n))
    for a in range(n):
        for b in range(n):
            s = 0.0
            for k in range(n):
                s += vectors[a, k] * values[k] * vectors[b, k]
            out[a, b] = s
    return out


@jit
def _spread(model, deviation, L_inv):  # type: ignore[no-untyped-def]
    """``(S, eps_M)``: ``S = sum_j delta_j |M_j|`` (``|M_j|``: ``M_j`` with its eigenvalues made positive, so
    ``Delta_j M_j <= delta_j |M_j|``) and ``eps_M = sum_j delta_j ||M_r^{-1/2} M_j M_r^{-1/2}||_2``."""
    nv, p = L_inv.shape[0], deviation.size
    L_inv_T = L_inv.T.copy()
    S = np.zeros((nv, nv))
    eps_M = 0.0
    for j in range(p):
        M_j = 0.5 * (model.M_theta[j] + model.M_theta[j].T)
        k = _single_diagonal(M_j)
        if k == -2:  # (zero: adds nothing)
            continue
        if k >= 0:  # c e_k e_k^T (a damping): |M_j| = |c| e_k e_k^T, ||L_inv M_j L_inv^T|| = |c| ||L_inv e_k||^2
            size = abs(M_j[k, k])
            column = 0.0
            for a in range(nv):
                column += L_inv[a, k] * L_inv[a, k]
            eps_M += deviation[j] * (size * column)
            S[k, k] += deviation[j] * size
            continue
        scaled = mm(mm(L_inv, M_j), L_inv_T)
        largest = 0.0
        for value in np.linalg.eigvalsh(0.5 * (scaled + scaled.T)):
            largest = max(largest, abs(value))
        eps_M += deviation[j] * largest
        if deviation[j] != 0.0:
            values, vectors = np.linalg.eigh(M_j)
            S += deviation[j] * _matrix_function(vectors, np.abs(values))
    return S, eps_M


@jit
def _single_diagonal(M):  # type: ignore[no-untyped-def]
    """``k`` where ``M`` is zero but for its entry ``(k, k)``; -2 where it is all zero, -1 otherwise."""
    n = M.shape[0]
    found = -2
    for a in range(n):
        for b in range(n):
            if M[a, b] != 0.0:
                if a != b or found != -2:
                    return -1
                found = a
    return found


@jit
def _lower_bound(model, M_r, S, eps_M, L_inv):  # type: ignore[no-untyped-def]
    """``(F_inv, mu)`` of the candidate lower bound with the largest ``mu`` that factors (ties in this order):
    ``(1 - eps_M) M_r``, ``M_r - S``, ``M_e(floor)``; ``mu = 0`` if none has ``mu > 0``."""
    mus = np.array([1.0 - eps_M, _lowest(L_inv, M_r - S), -np.inf])
    floor = M_r
    if model.has_floor:
        floor = effective_inertia(model, model.floor)
        mus[2] = _lowest(L_inv, floor)
    for c in np.argsort(-mus, kind="mergesort"):
        if not mus[c] > 0.0:
            break
        if c == 0:
            return L_inv / math.sqrt(mus[c]), mus[c]
        F_L, ok = cholesky_lower(M_r - S if c == 1 else floor)
        if ok:
            return _lower_inverse(F_L), mus[c]
    return L_inv, 0.0


# --------------------------------------------------------------------------- the step under an input
@jit
def rigid_step(u, model, ref):  # type: ignore[no-untyped-def]
    """The :class:`RigidReach` of the step under ``u`` ``(m,)`` for the step's :class:`RigidModel` and
    :class:`RigidReference`. The per-joint bound on ``|eta_k|`` is the least of ``||e_k||_{F^-1} gap`` (the whole
    gap), ``sum_j |X_kj| delta_j + max ||Delta_M M_r^{-1} e_k||_{F^-1} gap`` (first order, ``X = M_r^{-1} Phi``) and
    ``|N Phi|_k delta + ||e_k||_A gap_A`` (the midpoint)."""
    q, v, dt, M_theta = model.q, model.v, model.dt, model.M_theta
    nv, p = v.size, ref.theta_ref.size
    a0 = mv(ref.K, u) + ref.a_b
    q1 = np.empty(nv)
    for j in range(nv):
        q1[j] = q[j] + dt * (v[j] + dt * a0[j])
    Phi = model.C_theta.copy()  # Phi_j = C_j + M_j a0
    for j in range(p):
        for a in range(nv):
            s = 0.0
            for b in range(nv):
                s += M_theta[j, a, b] * a0[b]
            Phi[a, j] += s
    if ref.known:
        return RigidReach(a0, q1, Phi, 0.0, 0.0, np.zeros(p), np.zeros(p), np.zeros(nv))
    if not ref.mu > 0.0:
        return RigidReach(a0, q1, Phi, 0.0, 0.0, np.zeros(p), np.zeros(p), np.full(nv, np.inf))
    deviation, F_inv, A_half = ref.deviation, ref.F_inv, ref.A_half
    gap, x_gap = box_norm_with_vertex(mm(F_inv, Phi), deviation)
    gap_A, x_gap_A = box_norm_with_vertex(mm(A_half, Phi), deviation)
    whole = _column_norms(F_inv) * gap
    columns = _products(M_theta, ref.Mr_inv)  # (nv, p, nv): M_j M_r^-1 e_k (M_r^-1 symmetric: its rows are its columns)
    first = _abs_dot(mm(ref.Mr_inv, Phi), deviation) + box_norm_stack(_metric_stack(F_inv, columns), deviation) * gap
    middle = _abs_dot(mm(ref.N, Phi), deviation) + _column_norms(A_half) * gap_A
    reach = np.empty(nv)
    for k in range(nv):
        reach[k] = dt * dt * _least(_least(whole[k], first[k]), middle[k])
    return RigidReach(a0, q1, Phi, gap, gap_A, x_gap, x_gap_A, reach)


# --------------------------------------------------------------------------- the rows at an input
@jit
def rigid_assemble(u, model, ref, reach, h, target, h1, grad1, curvature, lift):  # type: ignore[no-untyped-def]
    """The rows at the input ``u`` (:class:`~iclsafe.rows.compiled.RowArrays`) for the step's :class:`RigidModel`,
    :class:`RigidReference` and :class:`RigidReach` under ``u``: per row ``h`` and ``target`` now, ``h1`` and its
    configuration gradient ``grad1`` ``(d, nv)`` at ``reach.q1``, the barriers' curvature bound ``curvature`` over the
    reach (read only with unknown parameters) and the lifting gain ``lift``. Each row takes the least of the three
    remainders (first order at ``M_r``, the whole gap, the midpoint), with that bound's ``phi`` and ``d phi / du``."""
    dt, B, M_theta = model.dt, model.B, model.M_theta
    theta_ref, Mr_inv, K = ref.theta_ref, ref.Mr_inv, ref.K
    Phi = reach.Phi
    d, m, p = h.size, u.size, theta_ref.size
    gain = (1.0 + lift * dt) * dt  # (1 + lambda dt) dt per row
    W = mm(grad1, Mr_inv)  # w per row
    a = mm(W, B)
    phi = mm(W, Phi)
    for i in range(d):
        a[i] *= gain[i]
        phi[i] *= -gain[i]
    psi_next = ((1.0 + lift * dt) * h1 - h) / dt
    products = _products(M_theta, W)
    phi_u = np.zeros((d, p, m))
    _input_slopes(products, K, gain, phi_u, range(d))  # d phi_ij / du = -gain_i K^T M_j w_i
    remainder = np.zeros(d)
    usable = ref.known or ref.mu > 0.0
    on_gap, on_gap_A = np.zeros(d), np.zeros(d)
    if not ref.known:
        remainder[:] = np.inf
        if usable:
            remainder = _remainders(grad1, products, M_theta, Phi, phi, phi_u, gain, reach.gap, reach.gap_A, ref, on_gap, on_gap_A)
            remainder += (1.0 + lift * dt) * curvature / dt
    c = psi_next - target - mv(a, u) - mv(phi, theta_ref) + remainder
    c_u = _c_slope(phi_u, theta_ref, remainder, usable and not ref.known, reach, ref, M_theta, on_gap, on_gap_A)
    return RowArrays(a, phi, c, remainder, psi_next, phi_u, c_u)


@jit
def _c_slope(phi_u, theta_ref, remainder, bounded, reach, ref, M_theta, on_gap, on_gap_A):  # type: ignore[no-untyped-def]
    """``d c / du`` ``(d, m)``: ``-(d phi / du)^T theta_ref``, plus, where the rows have finite remainders that
    bound (``bounded``), the remainders' slope through ``gap`` and ``gap_A`` (:func:`_gap_slope` at the
    :class:`RigidReach`'s vertices, times ``on_gap``, ``on_gap_A`` per row)."""
    d, p, m = phi_u.shape
    c_u = np.zeros((d, m))
    for i in range(d):
        for j in range(p):
            for col in range(m):
                c_u[i, col] -= phi_u[i, j, col] * theta_ref[j]
    finite = True
    for i in range(d):
        finite = finite and math.isfinite(remainder[i])
    if bounded and finite:
        slope_gap = _gap_slope(ref.F_inv, reach.Phi, reach.x_gap, M_theta, ref.K)
        slope_gap_A = _gap_slope(ref.A_half, reach.Phi, reach.x_gap_A, M_theta, ref.K)
        for i in range(d):
            for col in range(m):
                c_u[i, col] += on_gap[i] * slope_gap[col] + on_gap_A[i] * slope_gap_A[col]
    return c_u


@jit
def _remainders(grad1, products, M_theta, Phi, phi, phi_u, gain, gap, gap_A, ref, on_gap, on_gap_A):  # type: ignore[no-untyped-def]
    """Each row's remainder (without the curvature term) for the least of the three bounds, writing the chosen bound's
    ``phi`` and ``d phi / du`` into ``phi`` and ``phi_u`` (the first-order row's as given; zero for the whole gap;
    ``-gain N g`` terms for the midpoint), and what multiplies ``gap`` and ``gap_A`` in each chosen remainder into
    ``on_gap`` and ``on_gap_A`` (``(d,)`` each, for :func:`_gap_slope`)."""
    F_inv, N, A_half, K, deviation = ref.F_inv, ref.N, ref.A_half, ref.K, ref.deviation
    d = grad1.shape[0]
    # first order at M_r: |(Delta_M w)^T eta| <= ||Delta_M w||_{F^-1} ||Phi Delta||_{F^-1}
    second = gain * box_norm_stack(_metric_stack(F_inv, products), deviation) * gap
    # the whole gap: |g^T eta| <= ||g||_{F^-1} ||Phi Delta||_{F^-1}
    whole = gain * _row_norms(mm(grad1, F_inv.T.copy())) * gap
    # the midpoint: |g^T eta| <= |g^T N Phi Delta| + ||g||_A ||Phi Delta||_A, the first term kept in phi
    NG = mm(grad1, N)
    phi_mid = mm(NG, Phi)
    for i in range(d):
        phi_mid[i] *= -gain[i]
    mid = gain * _row_norms(mm(grad1, A_half)) * gap_A
    first = _abs_dot(phi, deviation) + second
    middle = _abs_dot(phi_mid, deviation) + mid
    out = np.empty(d)
    chosen_mid = np.zeros(d, dtype=np.bool_)
    for i in range(d):
        choice = _least_of_three(whole[i], first[i], middle[i])
        if choice == 0:
            out[i] = whole[i]
            phi[i] = 0.0
            phi_u[i] = 0.0
            on_gap[i] = whole[i] / gap if gap > 0.0 else 0.0
        elif choice == 1:
            out[i] = second[i]
            on_gap[i] = second[i] / gap if gap > 0.0 else 0.0
        else:
            out[i] = mid[i]
            phi[i] = phi_mid[i]
            chosen_mid[i] = True
            on_gap[i] = 0.0 * whole[i] / gap if gap > 0.0 else 0.0
            on_gap_A[i] = mid[i] / gap_A if gap_A > 0.0 else 0.0
    if chosen_mid.any():
        _input_slopes(_products(M_theta, NG), K, gain, phi_u, np.nonzero(chosen_mid)[0])
    return out


@jit
def _least(x, y):  # type: ignore[no-untyped-def]
    """``np.minimum(x, y)`` of two numbers: NaN if either is."""
    if math.isnan(x) or math.isnan(y):
        return math.nan
    return min(x, y)


@jit
def _least_of_three(x0, x1, x2):  # type: ignore[no-untyped-def]
    """The index of the least of three numbers, the first on ties and the first NaN if any (``np.argmin``'s)."""
    values = (x0, x1, x2)
    for k in range(3):
        if math.isnan(values[k]):
            return k
    best = 0
    if x1 < values[best]:
        best = 1
    if x2 < values[best]:
        best = 2
    return best


@jit
def _gap_slope(metric, Phi, x, M_theta, K):  # type: ignore[no-untyped-def]
    """``d gap / du`` ``(m,)`` of the bound ``max ||metric Phi Delta||`` at its maximising vertices ``x`` ``(p,)`` (the
    groups' side by side, :func:`box_norm_with_vertex`): ``Phi Delta`` moves with ``u`` as ``(sum_j Delta_j M_j) K``."""
    Z = mm(metric, Phi)
    nv, p = Z.shape
    m = K.shape[1]
    slope = np.zeros(m)
    for start in range(0, p, 10):
        stop = min(start + 10, p)
        value = np.zeros(nv)
        for a in range(nv):
            for j in range(start, stop):
                value[a] += Z[a, j] * x[j]
        norm = math.sqrt(np.sum(value * value))
        if norm > 0.0:
            moved = np.zeros((nv, nv))  # sum_j x_j M_j over the group
            for j in range(start, stop):
                moved += x[j] * M_theta[j]
            moves = mm(mm(metric, moved), K)  # d(Z x_g)/du
            for col in range(m):
                s = 0.0
                for a in range(nv):
                    s += moves[a, col] * value[a]
                slope[col] += s / norm
    return slope


# --------------------------------------------------------------------------- every set fused: the row contract
class RigidPrepare(NamedTuple):
    """:func:`rigid_prepare`'s inputs: the fused table (:class:`~iclsafe.dynamics._rows_kernels.RowTable`), its
    coordinate buffers (:class:`~iclsafe.dynamics._rows_kernels.Coordinates`), the :class:`RigidModel` (the
    dynamics' own arrays, filled in place at each update), ``kin`` (MuJoCo's handles and the chain table, as
    :mod:`iclsafe.dynamics._chain_kernels` reads it) and ``chained`` (some set is a chain: its points need MuJoCo's
    kinematics)."""

    table: RowTable
    coords: Coordinates
    model: RigidModel
    kin: tuple  # type: ignore[type-arg]
    chained: bool


class RigidRowsAt(NamedTuple):
    """:func:`rigid_rows`' inputs after ``u``, for one step (:func:`rigid_prepare`'s output): the model with this step's
    state, the :class:`RigidReference`, the table, this step's coordinates, ``h`` and ``target`` ``(d,)``, ``kin`` and
    ``chained``."""

    model: RigidModel
    ref: RigidReference
    table: RowTable
    coords: Coordinates
    h: np.ndarray
    target: np.ndarray
    kin: tuple  # type: ignore[type-arg]
    chained: bool


@jit
def own_rigid_state(model):  # type: ignore[no-untyped-def]
    """``model`` with this step's own copies of what the next update refills: the state ``q``, ``v``, ``M_f``,
    ``M_theta``, ``C_theta`` and ``f_0``; the other arrays (``B``, the floor) are shared."""
    return RigidModel(model.M_f.copy(), model.M_theta.copy(), model.C_theta.copy(), model.f_0.copy(), model.q.copy(), model.v.copy(),
                      model.B, model.floor, model.has_floor, model.dt)


@jit
def rigid_prepare(prepare, theta_ref, deviation, deviation_norm, theta_lower):  # type: ignore[no-untyped-def]
    """The step before the input for a fused table (``prepare``: :class:`RigidPrepare`): ``(h, psi, target, ys, at)``
    as the row contract gives them (:mod:`iclsafe.rows.compiled`), ``at`` a :class:`RigidRowsAt`. The chains' points
    and Jacobians at the last update and their points one step back come from MuJoCo's kinematics here.

    Raises:
        ConfigurationError: ``M_e`` factors neither at ``theta_ref`` nor on the way to the inertia floor.
    """
    table, buffers, shared, kin, chained = prepare
    step = own_rigid_state(shared)
    if chained:
        chains_now(kin, buffers, step.q, step.v, step.dt)
    n = table.kind.size
    h, psi, target = barrier_state(table, buffers, step.v, step.dt, np.empty(n), np.empty(n))
    ref = rigid_reference(step, theta_ref, deviation, deviation_norm, theta_lower)
    if not ref.factored:
        raise ConfigurationError(NOT_FACTORED)
    coords = own_coordinates(buffers)  # (once the chains' points are in)
    return h, psi, target, coords.ys, RigidRowsAt(step, ref, table, coords, h, target, kin, chained)


@jit
def rigid_rows(u, at):  # type: ignore[no-untyped-def]
    """The rows at ``u`` for a fused table (``at``: :class:`RigidRowsAt`): :func:`rigid_step`, the barriers at its next
    configuration (the chains' from MuJoCo's kinematics there) over its reach, :func:`rigid_assemble`."""
    step, ref, table, coords, h, target, kin, chained = at
    reach = rigid_step(u, step, ref)
    if chained:
        chains_at(kin, coords, reach.q1, True)
    n, nv = h.size, step.v.size
    h1, grad1, curvature = np.empty(n), np.empty((n, nv)), np.zeros(n)
    next_barriers(step.q, reach.q1, reach.reach, ref.known, table, coords, h1, grad1, curvature)
    return rigid_assemble(u, step, ref, reach, h, target, h1, grad1, curvature, table.lift)


@jit
def rigid_rows_usable(prepare, theta_lower):  # type: ignore[no-untyped-def]
    """Every context is usable by this form's layout (the reference's factor is checked by :func:`rigid_prepare`)."""
    return True


register_compiled_rows(RigidPrepare, RigidRowsAt, rigid_prepare, rigid_rows, rigid_rows_usable)
