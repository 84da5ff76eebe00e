"""Compiled per-step kernels of :class:`~iclsafe.estimator.ICLEstimator.update` (same maths as its docstring).

``check``: is the increment finite, and the self-check's residual ``||z - Y theta_hat||`` and
threshold ``||Y|| theta_UB + tol (||z|| + theta_bar ||Y||) + rounding``; ``advance``:
``theta_hat <- A theta_hat + c`` and the increment stored in the window's ring (zeros if refused);
``check_and_advance``: the two in one call, the second only when the self-check passed.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from .._jit import jit


@jit
def check(Y, z, theta, theta_ub, self_check, data_tolerance, theta_bar, eps):  # type: ignore[no-untyped-def]
    """``(accepted, residual, threshold)``; the self-check failed when ``accepted and residual > threshold``."""
    n, p = Y.shape
    yy = 0.0
    zz = 0.0
    for i in range(n):
        zz += z[i] * z[i]
        for j in range(p):
            yy += Y[i, j] * Y[i, j]
    accepted = math.isfinite(yy + zz)
    if not (accepted and self_check):
        return accepted, 0.0, math.inf
    rr = 0.0
    tt = 0.0
    for j in range(p):
        tt += theta[j] * theta[j]
    for i in range(n):
        e = z[i]
        for j in range(p):
            e -= Y[i, j] * theta[j]
        rr += e * e
    size_Y, size_z = math.sqrt(yy), math.sqrt(zz)
    rounding = 4 * (n + p) * eps * (size_z + size_Y * math.sqrt(tt))
    threshold = size_Y * theta_ub + data_tolerance * (size_z + theta_bar * size_Y) + rounding
    return accepted, math.sqrt(rr), threshold


@jit
def advance(A, theta, c, Y, z, accepted, Y_ring, z_ring, slot):  # type: ignore[no-untyped-def]
    """The new ``theta_hat`` ``(p,)``; the increment (or zeros) written to ring slot ``slot``."""
    p = theta.size
    out = np.empty(p)
    for i in range(p):
        acc = 0.0
        for j in range(p):
            acc += A[i, j] * theta[j]
        out[i] = acc + c[i]
    n = z.size
    for i in range(n):
        z_ring[slot, i] = z[i] if accepted else 0.0
        for j in range(Y.shape[1]):
            Y_ring[slot, i, j] = Y[i, j] if accepted else 0.0
    return out


class CheckSettings(NamedTuple):
    """How :func:`check` judges an increment: ``self_check`` on or off, the ``data_tolerance``, ``theta_bar`` (a bound on
    ``||theta||``) and the round-off unit ``eps`` (:meth:`~iclsafe.estimator.ICLEstimator.update`)."""

    self_check: bool
    data_tolerance: float
    theta_bar: float
    eps: float


@jit
def check_and_advance(A, theta, c, Y, z, theta_ub, settings, Y_ring, z_ring, slot):  # type: ignore[no-untyped-def]
    """:func:`check` (with the :class:`CheckSettings`), then :func:`advance` unless the self-check failed (then the
    estimator restarts first and advances from there): ``(accepted, residual, threshold, advanced, theta_hat)``,
    ``theta_hat`` the input one when not ``advanced``."""
    accepted, residual, threshold = check(Y, z, theta, theta_ub, settings.self_check, settings.data_tolerance, settings.theta_bar,
                                          settings.eps)
    if accepted and residual > threshold:
        return accepted, residual, threshold, False, theta
    return accepted, residual, threshold, True, advance(A, theta, c, Y, z, accepted, Y_ring, z_ring, slot)
