"""Compiled kernels of the discrete-step rows (:mod:`iclsafe.dynamics.euler_lagrange_rows`).

The same maths as :meth:`EulerLagrangeRowBuilder.rows_reference`, line for line, for the
built-in barriers (half-plane, parabola, disk), class-K functions (linear, cubic) and
coordinates (site or body position, joint positions); tests compare the two to 1e-12.
Barrier sets with anything else use the NumPy path. Compiled with ``numba.njit(cache=True)``
on first use (cached on disk, so a second process starts warm).

Barrier table: per row ``kind`` (0 half-plane ``n^T y - b``, 1 parabola ``y1^2/c - y2 - c``,
2 keep-out disk ``r - ||y - c||``) and ``params`` (half-plane: ``n`` then ``b``; parabola:
``c``; disk: centre then radius). Set table per set: first row, last row + 1, first
coordinate, dimension ``k``, ``lambda``, margin, class-K kind (0 linear, 1 cubic), gain,
affine (1.0/0.0).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

HALF_PLANE, PARABOLA, DISK = 0, 1, 2
LINEAR, CUBIC = 0, 1


@njit(cache=True)
def _abs_matvec(K, x):  # type: ignore[no-untyped-def]
    """``|K| x`` with ``0 * inf = 0`` for the entries of ``x``."""
    out = np.zeros(K.shape[0])
    for j in range(K.shape[1]):
        if x[j] > 0.0:
            for i in range(K.shape[0]):
                out[i] += abs(K[i, j]) * x[j]
    return out


@njit(cache=True)
def _mul(bound, size):  # type: ignore[no-untyped-def]
    """``bound * size`` with ``0 * inf = 0`` either way."""
    if bound == 0.0 or size == 0.0:
        return 0.0
    return bound * size


@njit(cache=True)
def prepare(Mbar, cbar, f, v, B, fixed_inertia, dofs, implicit, h, theta_ref, deviation, theta_lower, u_spread, u_ref, B_norms):  # type: ignore[no-untyped-def]
    """Section 4 before the barriers: ``(Mt_inv, N_ref, a_ref, v_star, eta_abs, a_abs, delta)``."""
    nv = v.size
    s_ref = theta_ref[0]
    s_lo = theta_lower[0]
    d_ref = np.zeros(nv)
    for j in range(dofs.size):
        d_ref[dofs[j]] = theta_ref[1 + j]
    N_ref = fixed_inertia.copy()
    for i in range(nv):
        N_ref[i, i] += implicit * h * d_ref[i]
    Mt = Mbar + N_ref / s_ref
    Mt_inv = np.linalg.inv(Mt)
    r_ref = B @ u_ref + f - s_ref * cbar - d_ref * v
    a_ref = Mt_inv @ r_ref / s_ref
    ds = deviation[0]
    v_star = v + implicit * h * a_ref
    Mr_inv = Mt_inv / s_ref
    y_abs = _abs_matvec(Mr_inv @ B, u_spread)
    g = Mr_inv @ (cbar + Mbar @ a_ref)
    for i in range(nv):
        y_abs[i] += ds * abs(g[i])
        for j in range(dofs.size):
            y_abs[i] += abs(Mr_inv[i, dofs[j]] * v_star[dofs[j]]) * deviation[1 + j]
    X = Mr_inv @ Mbar
    spread_x = np.zeros(nv)
    for i in range(nv):
        for l in range(nv):
            spread_x[i] += ds * abs(X[i, l])
        for j in range(dofs.size):
            spread_x[i] += implicit * h * abs(Mr_inv[i, dofs[j]]) * deviation[1 + j]
    x_norm = 0.0
    y_max = 0.0
    for i in range(nv):
        x_norm = max(x_norm, spread_x[i])
        y_max = max(y_max, y_abs[i])
    eta_abs = np.empty(nv)
    if x_norm < 0.5:
        for i in range(nv):
            eta_abs[i] = y_abs[i] + spread_x[i] * (y_max / (1.0 - x_norm))
    else:
        M_lo = s_lo * Mbar + fixed_inertia
        for j in range(dofs.size):
            M_lo[dofs[j], dofs[j]] += implicit * h * max(theta_lower[1 + j], 0.0)
        rhs = 0.0
        for j in range(u_spread.size):
            if B_norms[j] > 0.0:
                rhs += B_norms[j] * u_spread[j]
        rhs += ds * np.linalg.norm(cbar + Mbar @ a_ref)
        damp = 0.0
        for j in range(dofs.size):
            damp += (deviation[1 + j] * v_star[dofs[j]]) ** 2
        rhs += math.sqrt(damp)
        bound = rhs / np.linalg.eigvalsh(M_lo)[0]
        for i in range(nv):
            eta_abs[i] = bound
            if x_norm < 1.0:
                eta_abs[i] = min(bound, y_abs[i] + spread_x[i] * (y_max / (1.0 - x_norm)))
    a_abs = np.abs(a_ref) + eta_abs
    delta = h * (np.abs(v) + h * a_abs)
    return Mt_inv, N_ref, a_ref, v_star, eta_abs, a_abs, delta, d_ref


@njit(cache=True)
def chain_bounds(reach, hinge, slide, delta, over_step):  # type: ignore[no-untyped-def]
    """``(d1, d2, d3)`` of :meth:`PointOnChain.kinematic_bounds` (``reach`` = R, masks of the chain's dofs)."""
    omega = 0.0
    side = 0.0
    for j in range(delta.size):
        if hinge[j]:
            omega += delta[j]
        if slide[j]:
            side += delta[j]
    best1, best2, best3 = np.inf, np.inf, np.inf
    rhos = (reach, reach + side, 10.0 * (reach + side))
    for rho in rhos:
        if rho <= 0.0:
            if side > 0.0:
                continue
            return 0.0, 0.0, 0.0
        lam = omega + side / rho
        grow = math.exp(lam) if over_step else 1.0
        best1 = min(best1, rho * lam * grow)
        best2 = min(best2, rho * lam * lam * grow)
        best3 = min(best3, rho * lam * lam * lam * grow)
    return best1, best2, best3


@njit(cache=True)
def affine_bound(J, delta):  # type: ignore[no-untyped-def]
    """``sum_j ||J[:, j]|| delta_j`` with ``0 * inf = 0``."""
    out = 0.0
    for j in range(J.shape[1]):
        norm = 0.0
        for i in range(J.shape[0]):
            norm += J[i, j] * J[i, j]
        if norm > 0.0:
            out += math.sqrt(norm) * delta[j]
    return out


@njit(cache=True)
def _barrier(kind, params, y, k, g, H):  # type: ignore[no-untyped-def]
    """Value of a built-in barrier at ``y``; writes its gradient ``g`` (k) and Hessian ``H`` (k, k)."""
    for a in range(k):
        g[a] = 0.0
        for b in range(k):
            H[a, b] = 0.0
    if kind == HALF_PLANE:
        value = -params[k]
        for a in range(k):
            g[a] = params[a]
            value += params[a] * y[a]
        return value
    if kind == PARABOLA:
        c = params[0]
        g[0] = 2.0 * y[0] / c
        g[1] = -1.0
        H[0, 0] = 2.0 / c
        return y[0] * y[0] / c - y[1] - c
    # disk: r - ||y - c||
    radius = params[k]
    dist = 0.0
    for a in range(k):
        dist += (y[a] - params[a]) ** 2
    dist = math.sqrt(dist)
    r = dist
    if r <= 1e-12 * radius:
        r = 1e-12 * radius
        for a in range(k):
            g[a] = 0.0
        g[0] = -1.0
        u0 = 1.0
        for a in range(k):
            for b in range(k):
                ua = u0 if a == 0 else 0.0
                ub = u0 if b == 0 else 0.0
                H[a, b] = (ua * ub - (1.0 if a == b else 0.0)) / r
        return radius - dist
    for a in range(k):
        g[a] = -(y[a] - params[a]) / r
    for a in range(k):
        for b in range(k):
            H[a, b] = (g[a] * g[b] - (1.0 if a == b else 0.0)) / r
    return radius - dist


@njit(cache=True)
def _derivative_bounds(kind, params, y, k, radius):  # type: ignore[no-untyped-def]
    """``(G1, G2, G3)`` of the built-in barriers' ``derivative_bounds``."""
    if kind == HALF_PLANE:
        norm = 0.0
        for a in range(k):
            norm += params[a] * params[a]
        return math.sqrt(norm), 0.0, 0.0
    if kind == PARABOLA:
        c = params[0]
        reach = abs(y[0]) + radius
        return math.sqrt(1.0 + (2.0 * reach / c) ** 2), 2.0 / c, 0.0
    dist = 0.0
    for a in range(k):
        dist += (y[a] - params[a]) ** 2
    r_min = math.sqrt(dist) - radius
    if r_min <= 0.0:
        return 1.0, np.inf, np.inf
    return 1.0, 1.0 / r_min, 3.0 / (r_min * r_min)


@njit(cache=True)
def finish(  # type: ignore[no-untyped-def]
    Mt_inv, N_ref, a_ref, v_star, eta_abs, a_abs, delta, d_ref,
    cbar, f, v, B, dofs, implicit, h, s_ref, ds, deviation,
    set_table, row_kind, row_params, hinge_masks, slide_masks, reach,
    ys, Js, Jdots, Jdots_a,
):
    """The rows after :func:`prepare`: ``(a, phi, c, h, psi, target, remainder)``."""
    n_sets = set_table.shape[0]
    n_rows = row_kind.size
    nv = v.size
    n = np.zeros((n_rows, nv))
    b = np.zeros(n_rows)
    h_all = np.zeros(n_rows)
    psi_all = np.zeros(n_rows)
    target_all = np.zeros(n_rows)
    curvature = np.zeros(n_rows)
    g_y = np.zeros(3)
    H_y = np.zeros((3, 3))
    for s in range(n_sets):
        r0, r1 = int(set_table[s, 0]), int(set_table[s, 1])
        y0, k = int(set_table[s, 2]), int(set_table[s, 3])
        lam, margin = set_table[s, 4], set_table[s, 5]
        gamma_kind, gamma_gain = int(set_table[s, 6]), set_table[s, 7]
        affine = set_table[s, 8] > 0.5
        y = ys[y0 : y0 + k]
        J = Js[y0 : y0 + k]
        Jd = Jdots[y0 : y0 + k]
        Jda = Jdots_a[y0 : y0 + k]
        Jv = J @ v
        Jdv = Jd @ v
        Ja = J @ a_ref
        if affine:
            d1, d2, d3 = affine_bound(J, delta), 0.0, 0.0
            e1, e2 = affine_bound(J, eta_abs), 0.0
        else:
            d1, d2, d3 = chain_bounds(reach[s], hinge_masks[s], slide_masks[s], delta, True)
            e1, e2, _ = chain_bounds(reach[s], hinge_masks[s], slide_masks[s], eta_abs, False)
        w1 = 1.0 + lam * h
        w2 = h * (1.0 + 0.5 * lam * h)
        for i in range(r0, r1):
            Hv = _barrier(row_kind[i], row_params[i], y, k, g_y, H_y)
            Gy = g_y[:k]
            Hy = np.ascontiguousarray(H_y[:k, :k])
            Hm = Hv + margin
            g = Gy @ J
            psi = g @ v + lam * Hm
            HJv = Hy @ Jv
            Qv = HJv @ J + Gy @ Jd
            Qa = (Hy @ Ja) @ J
            if not affine:
                Qa = Qa + Gy @ Jda
            kappa = HJv @ Jv + Gy @ Jdv
            kappa = kappa - h * h * (Qa @ a_ref)
            Qv = Qv + h * Qa
            G1, G2, G3 = _derivative_bounds(row_kind[i], row_params[i], y, k, d1)
            G1_0, G2_0, _ = _derivative_bounds(row_kind[i], row_params[i], y, k, 0.0)
            F3 = _mul(G3, d1 * d1 * d1) + 3.0 * _mul(G2, d1 * d2) + _mul(G1, d3)
            E2 = h * h * (_mul(G2_0, e1 * e1) + _mul(G1_0, e2))
            kappa_lo = kappa - 2.0 * h * (np.abs(Qv) @ a_abs) - E2 - F3 / (h * h)
            gamma = gamma_gain * psi if gamma_kind == LINEAR else gamma_gain * psi * psi * psi
            target = psi - h * gamma
            if psi <= 0.0:
                target = min(target, 0.0)
            limit = -Hm / h + 0.5 * h * min(kappa_lo, 0.0)
            target = limit if (math.isnan(limit) or limit < target) else target  # np.minimum: NaN propagates
            extra = w2 * E2 + (0.5 + lam * h / 6.0) * F3 / h
            for j in range(nv):
                n[i, j] = g[j] + (2.0 * w2 / w1) * Qv[j]
            b[i] = (target - w1 * (g @ v) - lam * Hm - w2 * kappa - extra) / (h * w1)
            curvature[i] = extra / (h * w1)
            h_all[i] = Hv
            psi_all[i] = psi
            target_all[i] = target
    W = n @ Mt_inv
    NW = W @ N_ref
    c_N = NW @ a_ref
    p = 1 + dofs.size
    phi = np.empty((n_rows, p))
    c = W @ f - c_N
    remainder = np.zeros(n_rows)
    Wc = W @ cbar
    for i in range(n_rows):
        phi[i, 0] = -Wc[i] - b[i] + c_N[i] / s_ref
        rem = 0.0
        for l in range(nv):
            rem += _mul((ds / s_ref) * abs(NW[i, l]), eta_abs[l]) if ds != 0.0 else 0.0
        for j in range(dofs.size):
            dof = dofs[j]
            phi[i, 1 + j] = -W[i, dof] * v_star[dof]
            c[i] += implicit * h * W[i, dof] * d_ref[dof] * a_ref[dof]
        for j in range(dofs.size):
            dof = dofs[j]
            extra_w = implicit * h * abs(W[i, dof]) * deviation[1 + j]
            if extra_w != 0.0:
                # the dof's entry of |Delta w| gets I h dd |w_dof| on top of (ds/s_ref)|N_ref w|
                base = (ds / s_ref) * abs(NW[i, dof])
                rem += _mul(base + extra_w, eta_abs[dof]) - _mul(base, eta_abs[dof])
        c[i] += rem
        remainder[i] = rem + s_ref * curvature[i]
    return W @ B, phi, c, h_all, psi_all, target_all, remainder


@njit(cache=True)
def regressor_rows(x, Y, g, theta_ref, u_ref, deviation, deviation_norm, spread, h, set_table, row_kind, row_params, row_linear):  # type: ignore[no-untyped-def]
    """The paper form's rows (:meth:`RegressorRowBuilder.rows_reference`, line for line):
    ``(a, phi, c, h, psi, target, remainder)``. Set table per set: first row, last row + 1,
    margin, class-K kind, gain."""
    n, p = Y.shape
    m = g.shape[1]
    xdot_ref = Y @ theta_ref + g @ u_ref
    by_coordinate = 0.0
    frob = 0.0
    for j in range(p):
        col = 0.0
        for i in range(n):
            col += Y[i, j] * Y[i, j]
        frob += col
        by_coordinate += math.sqrt(col) * deviation[j]
    by_norm = math.sqrt(frob) * deviation_norm if math.isfinite(deviation_norm) else math.inf
    through_inputs = 0.0
    for j in range(m):
        norm = 0.0
        for i in range(n):
            norm += g[i, j] * g[i, j]
        if norm > 0.0:
            through_inputs += math.sqrt(norm) * spread[j]
    eta_max = min(by_coordinate, by_norm) + through_inputs
    speed = math.sqrt(xdot_ref @ xdot_ref) + eta_max
    n_rows = row_kind.size
    ntil = np.empty((n_rows, n))
    c = np.empty(n_rows)
    value = np.empty(n_rows)
    psi = np.empty(n_rows)
    target_all = np.empty(n_rows)
    remainder = np.zeros(n_rows)
    grad = np.zeros(n)
    hess = np.zeros((n, n))
    for s in range(set_table.shape[0]):
        r0, r1 = int(set_table[s, 0]), int(set_table[s, 1])
        margin, gamma_kind, gain = set_table[s, 2], int(set_table[s, 3]), set_table[s, 4]
        for i in range(r0, r1):
            value[i] = _barrier(row_kind[i], row_params[i], x, n, grad, hess)
            for a in range(n):
                ntil[i, a] = grad[a]
            if not row_linear[i]:
                g2 = _derivative_bounds(row_kind[i], row_params[i], x, n, 0.0)[1]
                g3 = _derivative_bounds(row_kind[i], row_params[i], x, n, h * speed)[2]
                Hx = hess @ xdot_ref
                for a in range(n):
                    ntil[i, a] += h * Hx[a]
                remainder[i] = 0.5 * h * g2 * eta_max**2 + (h * h / 6.0) * g3 * speed**3
                c[i] = -0.5 * h * (xdot_ref @ Hx)
            else:
                c[i] = 0.0
            Bm = value[i] + margin
            psi[i] = Bm
            gamma = gain * Bm if gamma_kind == LINEAR else gain * Bm * Bm * Bm
            target = Bm - h * gamma
            if Bm <= 0.0:
                target = min(target, 0.0)
            target_all[i] = target
            c[i] += (Bm - target) / h + remainder[i]
    return ntil @ g, ntil @ Y, c, value, psi, target_all, remainder
