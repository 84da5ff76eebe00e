"""Compiled kernels of the safety filter's per-step bookkeeping (:mod:`iclsafe.filter.safety_filter`).

The per-step path of :meth:`SafetyFilter.context`, :meth:`SafetyFilter.bound`, :meth:`SafetyFilter.build`
and the skip test of :meth:`SafetyFilter.solve` for the built-in parameter sets: ``Box`` (kind 0: ``p1 =
lower``, ``p2 = upper``) and ``Ball`` (kind 1: ``p1 = centre``, ``p2[0] = radius``). Modes: 0 robust, 1 icl,
2 oracle. The formulas are written once, beside what they belong to: the sets' support and projection in
:mod:`iclsafe.parameters`, the transported set and the eq.-17 bound in :mod:`iclsafe.estimator.transported`,
the contexts in :mod:`iclsafe.filter.uncertainty`; the reference path (any other parameter set) calls the
same functions with the set's own support.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from .._borrow import borrow
from .._jit import inline_jit, jit
from .._linalg import mv
from ..parameters.ball import KIND as BALL  # noqa: F401 - the kinds the dispatch knows
from ..parameters.ball import ball_project, ball_support
from ..parameters.box import KIND as BOX
from ..parameters.box import box_project, box_support
from ..estimator.transported import adaptive_bound, excursion_rows, narrowed_deviation, transport_rows
from .uncertainty import icl_context, robust_context

ROBUST, ICL, ORACLE = 0, 1, 2
REACH = 1e-12
FEASIBLE = 1e-7
"""The scaled violation a solver's answer may have and still count as solved (both the Python and the compiled loop)."""
BACKOFF = 1e-7
"""The fraction of the input range every solve asks more of each scaled row at first (:func:`start_backoff`)."""


@jit
def start_backoff(lo, hi, u_nom, out):  # type: ignore[no-untyped-def]
    """How much more than the rows say each solve asks of each scaled row, at first, into ``out`` ``(d,)``:
    ``BACKOFF`` of the input box's widest range (of ``1 + |u_nom_j|`` for an input unlimited on a side), at least
    ``2 FEASIBLE``, so that the barriers' curvature in ``u`` over the solver's move and the solver's own tolerance
    leave its answer inside the rows' exact check. ``lo``, ``hi``, ``u_nom`` ``(m,)``: this step's box (it moves
    with the state for force-limited servos). The one implementation both the filter's step and the compiled chunk
    call."""
    size = 0.0
    for j in range(lo.size):
        if math.isfinite(lo[j]) and math.isfinite(hi[j]):
            size = max(size, hi[j] - lo[j])
        else:
            size = max(size, 1.0 + abs(u_nom[j]))
    out[:] = max(BACKOFF * size, 2.0 * FEASIBLE)


@inline_jit
def support(kind, p1, p2, phi):  # type: ignore[no-untyped-def]
    """``sigma_Theta(phi_i)`` per row of ``phi`` ``(d, p)`` (the set's own kernel)."""
    if kind == BOX:
        return box_support(p1, p2, phi)
    return ball_support(p1, p2, phi)


@jit
def project(kind, p1, p2, theta):  # type: ignore[no-untyped-def]
    """The member of ``Theta`` nearest ``theta`` (the set's own kernel)."""
    if kind == BOX:
        return box_project(p1, p2, theta)
    return ball_project(p1, p2, theta)


class BoundInputs(NamedTuple):
    """What the bound kernels read besides the rows, for one step (one structure, built by
    :meth:`SafetyFilter._bound_args` or, in a compiled chunk, from the estimator's state).

    ``mode`` (:data:`ROBUST`, :data:`ICL`, :data:`ORACLE`; already robust when the estimate is unusable); the
    parameter set ``kind`` with ``p1``, ``p2`` (module docstring); the estimate ``theta_hat`` ``(p,)`` and its
    certificate ``theta_ub`` (icl); ``use_transport`` and the transported set (``basis`` ``(p, p)``, ``decay_n`` ``(p,)``
    = ``decay ** steps``, ``anchor`` ``(p, p)``, ``theta0`` ``(p,)``, ``allowance``: :mod:`iclsafe.estimator.transported`);
    ``theta_true`` ``(p,)`` (oracle).
    """

    mode: int
    kind: int
    p1: np.ndarray
    p2: np.ndarray
    theta_hat: np.ndarray
    theta_ub: float
    use_transport: bool
    basis: np.ndarray
    decay_n: np.ndarray
    anchor: np.ndarray
    theta0: np.ndarray
    allowance: float
    theta_true: np.ndarray


@inline_jit
def excursion(kind, p1, p2, basis, decay_n, anchor, theta0, allowance, phi):  # type: ignore[no-untyped-def]
    """``max phi_i^T (theta - theta_hat)`` over the transported set (:class:`BoundInputs`' fields), per row."""
    moved = transport_rows(basis, decay_n, anchor, phi)
    return excursion_rows(support(kind, p1, p2, moved), moved, theta0, phi, allowance)


@inline_jit
def bound(b, phi):  # type: ignore[no-untyped-def]
    """``theta_con`` per row of ``phi`` ``(d, p)`` under ``b`` (:class:`BoundInputs`)."""
    mode = b.mode
    if mode == ORACLE:
        return mv(phi, b.theta_true)
    kind, p1, p2 = b.kind, b.p1, b.p2
    robust = support(kind, p1, p2, phi)
    if mode == ROBUST:
        return robust
    use = b.use_transport
    moved = excursion(kind, p1, p2, b.basis, b.decay_n, b.anchor, b.theta0, b.allowance, phi) if use else robust
    return adaptive_bound(robust, phi, b.theta_hat, b.theta_ub, moved, use)


@inline_jit
def context(b, box_lower, box_upper, diameter):  # type: ignore[no-untyped-def]
    """``(theta_ref, deviation, deviation_norm, theta_lower)`` of :func:`~iclsafe.filter.uncertainty.parameter_context`
    under ``b`` (:class:`BoundInputs`; and the transported set's per-coordinate deviation for icl), with the
    parameter set's bounding box ``box_lower``, ``box_upper`` ``(p,)`` and its ``diameter``."""
    mode, hat = b.mode, b.theta_hat
    p = hat.size
    if mode == ORACLE:
        return b.theta_true.copy(), np.zeros(p), 0.0, b.theta_true.copy()
    kind, p1, p2 = b.kind, b.p1, b.p2
    centre = 0.5 * (p1 + p2) if kind == BOX else p1.copy()
    if mode == ROBUST:
        return robust_context(centre, box_lower, box_upper, diameter)
    ref, deviation, norm, lower = icl_context(project(kind, p1, p2, hat), box_lower, box_upper, b.theta_ub, centre, diameter)
    if b.use_transport:
        basis, decay_n, anchor, theta0, allowance = b.basis, b.decay_n, b.anchor, b.theta0, b.allowance
        eye = np.eye(p)
        up = excursion(kind, p1, p2, basis, decay_n, anchor, theta0, allowance, eye)
        down = excursion(kind, p1, p2, basis, decay_n, anchor, theta0, allowance, -eye)
        deviation, lower = narrowed_deviation(deviation, lower, np.maximum(up, down), hat, ref, box_lower)
    return ref, deviation, norm, lower


@jit
def row_norms(a):  # type: ignore[no-untyped-def]
    """``||a_i||`` per row, shape ``(d,)``."""
    d, m = a.shape
    norms = np.empty(d)
    for i in range(d):
        s = 0.0
        for j in range(m):
            s += a[i, j] * a[i, j]
        norms[i] = math.sqrt(s)
    return norms


@jit
def scaled_rows(a, c, theta_con):  # type: ignore[no-untyped-def]
    """``(G, b, scale, unreachable, rows_finite)``: row ``i`` of ``a u + theta_con + c <= 0`` divided by
    ``||a_i||``; a row whose ``||a_i||`` is below ``REACH`` of the largest keeps ``G_i = 0`` and
    ``b_i = max(-(theta_con_i + c_i), 0)`` (unreachable when that is negative: no input helps)."""
    d, m = a.shape
    scale = row_norms(a)
    reach_floor = REACH * max(scale.max() if d else 0.0, 1e-300)
    G = np.zeros((d, m))
    b = np.empty(d)
    unreachable = np.zeros(d, dtype=np.bool_)
    rows_finite = np.ones(d, dtype=np.bool_)
    for i in range(d):
        reach = scale[i] > reach_floor
        safe = scale[i] if reach else 1.0
        hi = -(theta_con[i] + c[i]) / safe
        if reach:
            for j in range(m):
                G[i, j] = a[i, j] / safe
                rows_finite[i] = rows_finite[i] and math.isfinite(G[i, j])
            b[i] = hi
        else:
            unreachable[i] = hi < 0.0
            b[i] = max(hi, 0.0) if not math.isnan(hi) else hi
        scale[i] = safe
        rows_finite[i] = rows_finite[i] and math.isfinite(b[i])
    return G, b, scale, unreachable, rows_finite


@jit
def rows_hold(G, b, unreachable, rows_finite, u):  # type: ignore[no-untyped-def]
    """Every row is finite, reachable and holds at ``u`` (``G u <= b``)."""
    d, m = G.shape
    for i in range(d):
        if unreachable[i] or not rows_finite[i]:
            return False
        value = 0.0
        for j in range(m):
            value += G[i, j] * u[j]
        if not value <= b[i]:
            return False
    return True


@jit
def assemble(a, c, theta_con, u_nom, lb, ub):  # type: ignore[no-untyped-def]
    """The scaled rows and the skip test: ``(G, b, scale, unreachable, candidate, nominal_ok, rows_finite)``."""
    G, b, scale, unreachable, rows_finite = scaled_rows(a, c, theta_con)
    m = u_nom.size
    candidate = np.empty(m)
    for j in range(m):
        candidate[j] = min(max(u_nom[j], lb[j]), ub[j])
    ok = rows_hold(G, b, unreachable, rows_finite, candidate)
    return G, b, scale, unreachable, candidate, ok, rows_finite


@jit
def applied(x, lb, ub, u_nom, u_lower, u_upper, active_tolerance):  # type: ignore[no-untyped-def]
    """``(u, active)``: ``x`` clipped to ``[lb, ub]``, and whether it differs from the actuator-clipped nominal by more than
    ``active_tolerance (1 + max |u_nom|)``."""
    m = x.size
    u = np.empty(m)
    gap = 0.0
    size = 0.0
    for j in range(m):
        u[j] = min(max(x[j], lb[j]), ub[j])
        clipped = min(max(u_nom[j], u_lower[j]), u_upper[j])
        gap = max(gap, abs(u[j] - clipped))
        size = max(size, abs(u_nom[j]))
    return u, gap > active_tolerance * (1.0 + size)


@jit
def slope_probes(phi, phi_u):  # type: ignore[no-untyped-def]
    """``(probes, steps)`` for :func:`bound_slope`: ``probes[i m + j] = phi_i + steps[i, j] phi_u[i, :, j]``, each step
    ``1e-7 ||phi_i|| / ||phi_u[i, :, j]||`` (0 where ``phi_i`` does not move with ``u_j``)."""
    d, p, m = phi_u.shape
    probes = np.empty((d * m, p))
    steps = np.zeros((d, m))
    for i in range(d):
        norm = 0.0
        for k in range(p):
            norm += phi[i, k] * phi[i, k]
        norm = math.sqrt(norm)
        for j in range(m):
            size = 0.0
            for k in range(p):
                size += phi_u[i, k, j] * phi_u[i, k, j]
            size = math.sqrt(size)
            if size > 0.0:
                steps[i, j] = 1e-7 * (norm + 1e-300) / size
            for k in range(p):
                probes[i * m + j, k] = phi[i, k] + steps[i, j] * phi_u[i, k, j]
    return probes, steps


@inline_jit
def bound_slope(b, phi, phi_u, theta_con):  # type: ignore[no-untyped-def]
    """``d theta_con_i(phi_i(u)) / du`` per row, shape ``(d, m)``, by one-sided differences of :func:`bound`
    along each ``phi_u[i, :, j]`` (see :meth:`SafetyFilter.bound_slope`)."""
    probes, steps = slope_probes(phi, phi_u)
    moved = bound(b, probes)
    d, m = steps.shape
    slope = np.zeros((d, m))
    for i in range(d):
        for j in range(m):
            if steps[i, j] > 0.0:
                value = (moved[i * m + j] - theta_con[i]) / steps[i, j]
                if math.isfinite(value):
                    slope[i, j] = value
    return slope


class Linearised(NamedTuple):
    """One linearisation's QP and its exact check (:func:`linearised_problem`): the bound ``theta_con`` ``(d,)``, the
    model rows ``a`` ``(d, m)`` and ``c`` ``(d,)`` (``a u + theta_con + c <= 0`` to first order around the rows' input),
    the scaled QP rows ``G u <= b`` (``(d, m)``, ``(d,)``) with their ``scale`` and ``unreachable`` mask ``(d,)``,
    whether the box-clipped nominal input meets them (``nominal_ok``), and ``excess`` ``(d,)``, each row's exact value
    at the rows' input (``<= 0``: it holds there)."""

    theta_con: np.ndarray
    a: np.ndarray
    c: np.ndarray
    G: np.ndarray
    b: np.ndarray
    scale: np.ndarray
    unreachable: np.ndarray
    nominal_ok: bool
    excess: np.ndarray


@jit
def linearised_problem(b, a, phi, c, phi_u, c_u, u_lin, u_nom, lb, ub):  # type: ignore[no-untyped-def]
    """One linearisation's QP and its check, fused, for rows ``a u + phi theta + c <= 0`` built at ``u_lin`` with their
    slopes ``phi_u``, ``c_u`` in ``u`` and the bound inputs ``b`` (:class:`BoundInputs`): the :class:`Linearised` QP,
    with the model rows ``a + d theta_con/du + dc/du`` (:meth:`SafetyFilter.build`) and ``excess = a^T u_lin +
    theta_con + c`` (exact at ``u_lin``): :func:`exact_check`, then :func:`model_rows`."""
    theta_con, excess = exact_check(b, a, phi, c, u_lin)
    return model_rows(b, (a, phi, c, phi_u, c_u), u_lin, u_nom, lb, ub, theta_con, excess)


@jit
def exact_check(b, a, phi, c, u_lin):  # type: ignore[no-untyped-def]
    """``(theta_con, excess)`` of rows ``a u + phi theta + c <= 0`` built at ``u_lin`` under the bound inputs ``b``:
    the bound ``theta_con = bound(b, phi)`` and each row's exact value there, ``excess = a^T u_lin + theta_con + c``
    (shapes ``(d,)``; what decides whether ``u_lin`` is accepted, before any QP is built)."""
    b, a, phi, c, u_lin = borrow((b, a, phi, c, u_lin))
    theta_con = bound(b, phi)
    d, m = a.shape
    excess = np.empty(d)
    for i in range(d):
        value = 0.0
        for j in range(m):
            value += a[i, j] * u_lin[j]
        excess[i] = value + theta_con[i] + c[i]
    return theta_con, excess


@jit
def model_rows(b, rows, u_lin, u_nom, lb, ub, theta_con, excess):  # type: ignore[no-untyped-def]
    """:func:`linearised_problem` after :func:`exact_check`: the first-order model of the rows ``rows`` = ``(a, phi,
    c, phi_u, c_u)`` around ``u_lin``, with the bound's slope in ``u`` (:func:`bound_slope`), scaled
    (:func:`assemble`): the :class:`Linearised` QP."""
    b, rows, u_lin, u_nom, lb, ub = borrow((b, rows, u_lin, u_nom, lb, ub))  # (theta_con and excess are returned)
    a, phi, c, phi_u, c_u = rows
    slope = bound_slope(b, phi, phi_u, theta_con)
    d, m = a.shape
    a_model = a + slope + c_u
    c_model = c.copy()
    for i in range(d):
        shift = 0.0
        for j in range(m):
            shift += (slope[i, j] + c_u[i, j]) * u_lin[j]
        c_model[i] -= shift
    G, rhs, scale, unreachable, _, nominal_ok, _ = assemble(a_model, c_model, theta_con, u_nom, lb, ub)
    return Linearised(theta_con, a_model, c_model, G, rhs, scale, unreachable, nominal_ok, excess)


@inline_jit
def accepted(theta_con, excess):  # type: ignore[no-untyped-def]
    """The :class:`Linearised` of rows their input passes (every ``excess <= 0``): ``theta_con`` and ``excess``, and no
    model (``a`` and ``G`` with no columns, ``c`` and ``b`` zero, ``scale`` ones, ``nominal_ok``): a step that stops
    there solves no QP and reads nothing else of it."""
    d = excess.size
    return Linearised(theta_con, np.zeros((d, 0)), np.zeros(d), np.zeros((d, 0)), np.zeros(d), np.ones(d), np.zeros(d, dtype=np.bool_),
                      True, excess)


@jit
def tightened(G, b, unreachable, backoff, u_nom, lb, ub):  # type: ignore[no-untyped-def]
    """``(b - backoff on the reachable rows, usual, nominal_ok)`` for the next solve (:meth:`SafetyProblem.tightened`):
    ``usual`` when every row is finite and reachable and ``u_nom`` is finite (the solver's usual case);
    ``nominal_ok`` when then the box-clipped ``u_nom`` meets every tightened row."""
    d, m = G.shape
    tight = np.empty(d)
    usual = True
    for j in range(m):
        usual = usual and math.isfinite(u_nom[j])
    for i in range(d):
        tight[i] = b[i] - (0.0 if unreachable[i] else backoff[i])
        usual = usual and not unreachable[i] and math.isfinite(tight[i])
        for j in range(m):
            usual = usual and math.isfinite(G[i, j])
    candidate = np.empty(m)
    for j in range(m):
        candidate[j] = min(max(u_nom[j], lb[j]), ub[j])
    nominal_ok = usual and rows_hold(G, tight, unreachable, np.ones(d, dtype=np.bool_), candidate)
    return tight, usual, nominal_ok


@jit
def answer_holds(G, b, x, tolerance):  # type: ignore[no-untyped-def]
    """``x`` is finite and every row holds to ``tolerance``: ``max_i (G_i x - b_i) <= tolerance``."""
    d, m = G.shape
    for j in range(m):
        if not math.isfinite(x[j]):
            return False
    for i in range(d):
        value = 0.0
        for j in range(m):
            value += G[i, j] * x[j]
        if value - b[i] > tolerance:
            return False
    return True
