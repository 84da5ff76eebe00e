"""Compiled per-step kernels of :class:`~iclsafe.estimator.ICLEstimator.update` (same maths as its docstring).

``check``: is the increment finite, and the self-check's residual ``||z - Y theta_hat||`` and
threshold ``||Y|| theta_UB + tol (||z|| + theta_bar ||Y||) + rounding``; ``advance``:
``theta_hat <- A theta_hat + c`` and the increment stored in the window's ring (zeros if refused);
``check_and_advance``: the two in one call, the second only when the self-check passed; ``sample``: a sample of the
windowed integrals and the update it sets (:meth:`~iclsafe.estimator.ICLEstimator._sample`, the maths below).

The estimator's scalar state travels as one float array, ``scalars``, indexed by :data:`THETA_UB` ...
:data:`REJECTED_SAMPLES` (:meth:`~iclsafe.estimator.ICLEstimator.pack`): the compiled chunk of steps and the
estimator's own Python both read and write it, so both take the same numbers.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .._jit import jit
from .transported import decayed

_EPS = 2.220446049250313e-16  # (np.finfo(float).eps)

THETA_UB, FLOOR, PHI_NORM, SINCE_SAMPLE, UPDATES, STEPS_TOTAL, CONTRACTION, FLOOR_INCREMENT, LAMBDA_MIN = range(9)
GAIN, RESIDUAL_WEIGHT, N_SAMPLES, REJECTED_SAMPLES = range(9, 13)
N_SCALARS = 13
"""Where each scalar of the estimator's state is in ``scalars``: the certificate ``theta_UB`` and its floating-point
part (``FLOOR``), ``PHI_NORM`` (the product of contractions, >= ``||Phi||``), the steps since the last sample, the
updates since the restart and in all, the update's ``CONTRACTION`` and ``FLOOR_INCREMENT`` per step, ``LAMBDA_MIN``
(a rounding-safe lower bound on ``lambda_min(S)``), the gain ``k_CL``, the certificate's residual weight
``sum_j ||Ycal_j||_F (sum_k ||z_k|| + theta_bar sum_k ||Y_k||_F)``, the samples taken and the samples dropped
(counts are stored as floats, exact below 2^53)."""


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


class SampleSettings(NamedTuple):
    """What :func:`sample` needs of the estimator's settings: ``rate`` [1/s] (0: the gain in ``scalars`` is fixed), the
    step ``dt`` [s], the largest ``k_CL dt`` (``max_gain_step``), ``data_tolerance``, ``theta_bar`` (a bound on
    ``||theta||``) and ``vartheta_bar`` (the certificate's value at its start or last restart: ``vartheta_bar``, or the
    farthest distance a self-check restarted it at)."""

    rate: float
    dt: float
    max_gain_step: float
    data_tolerance: float
    theta_bar: float
    vartheta_bar: float


@jit
def phi1(x):  # type: ignore[no-untyped-def]
    """``(1 - exp(-x)) / x`` for ``x >= 0``, 1 at ``x <= 1e-300``; stable for small ``x`` (``expm1``)."""
    return -math.expm1(-x) / x if x > 1e-300 else 1.0


@jit
def _window_sums(Y_ring, z_ring):  # type: ignore[no-untyped-def]
    """``(Ycal, Zcal, size_z, size_Y)``: the window's sums ``sum_k Y_k`` ``(n, p)``, ``sum_k z_k`` ``(n,)`` and
    ``sum_k ||z_k||``, ``sum_k ||Y_k||_F``."""
    W, n, p = Y_ring.shape
    Ycal = np.zeros((n, p))
    zcal = np.zeros(n)
    size_z = 0.0
    size_Y = 0.0
    for k in range(W):
        zz = 0.0
        yy = 0.0
        for i in range(n):
            zcal[i] += z_ring[k, i]
            zz += z_ring[k, i] * z_ring[k, i]
            for j in range(p):
                Ycal[i, j] += Y_ring[k, i, j]
                yy += Y_ring[k, i, j] * Y_ring[k, i, j]
        size_z += math.sqrt(zz)
        size_Y += math.sqrt(yy)
    return Ycal, zcal, size_z, size_Y


@jit
def _stacked(S, r, Ycal, zcal):  # type: ignore[no-untyped-def]
    """``(S + Ycal^T Ycal, r + Ycal^T Zcal)`` (exactly symmetric: entry ``(a, b)`` sums the same products as ``(b, a)``
    in the same order)."""
    n, p = Ycal.shape
    S_new = np.empty((p, p))
    r_new = np.empty(p)
    for a in range(p):
        acc = 0.0
        for i in range(n):
            acc += Ycal[i, a] * zcal[i]
        r_new[a] = r[a] + acc
        for b in range(p):
            acc = 0.0
            for i in range(n):
                acc += Ycal[i, a] * Ycal[i, b]
            S_new[a, b] = S[a, b] + acc
    return S_new, r_new


@jit
def _exact_update(l, V, kh, r):  # type: ignore[no-untyped-def]
    """``(A, c, decay)`` of the exact step on the eigenbasis ``S = V diag(l) V^T`` with ``k_CL dt = kh``:
    ``decay = e^{-kh l+}``, ``A = V diag(decay) V^T``, ``c = V diag(kh phi1(kh l+)) V^T r`` (``l+ = max(l, 0)``)."""
    p = l.size
    decay = np.empty(p)
    weighted = np.zeros(p)  # diag(kh phi1(kh l+)) V^T r
    for j in range(p):
        lp = max(l[j], 0.0)
        decay[j] = math.exp(-kh * lp)
        for a in range(p):
            weighted[j] += V[a, j] * r[a]
        weighted[j] *= kh * phi1(kh * lp)
    A = np.zeros((p, p))
    c = np.zeros(p)
    for a in range(p):
        for j in range(p):
            c[a] += V[a, j] * weighted[j]
            for b in range(p):
                A[a, b] += V[a, j] * decay[j] * V[b, j]
    return A, c, decay


@jit
def _transport(basis, decay, anchor, steps, V):  # type: ignore[no-untyped-def]
    """The transported set moved to the new eigenbasis ``V``: ``anchor <- V^T Phi_s`` (in place) with
    ``Phi_s = basis diag(decay^steps) anchor``, the product at this sample."""
    p = decay.size
    decay_n = decayed(decay, steps)
    phi_s = np.zeros((p, p))
    for a in range(p):
        for j in range(p):
            for b in range(p):
                phi_s[a, b] += basis[a, j] * decay_n[j] * anchor[j, b]
    for a in range(p):
        for b in range(p):
            acc = 0.0
            for j in range(p):
                acc += V[j, a] * phi_s[j, b]
            anchor[a, b] = acc


@jit
def sample(Y_ring, z_ring, S, r, A, c, basis, decay, anchor, scalars, settings):  # type: ignore[no-untyped-def]
    """A sample of the window ``Y_ring`` ``(W, n, p)``, ``z_ring`` ``(W, n)``, and the update it sets; ``True`` if taken.

    The window's sums ``Ycal = sum_k Y_k``, ``Zcal = sum_k z_k`` join the stack, ``S += Ycal^T Ycal``,
    ``r += Ycal^T Zcal``; on the eigenbasis ``S = V diag(l) V^T`` (LAPACK's ``syevd``) the exact update over one step
    is ``A = V diag(e^{-k_CL l dt}) V^T``, ``c = V diag(k_CL dt phi1(k_CL l dt)) V^T r`` and the certificate's
    contraction ``e^{-k_CL lambda_min dt}``, with ``lambda_min = max(l_0 - 8 p eps l_max, previous, 0)`` (a lower
    bound whatever the rounding of ``syevd``, which never decreases since ``S`` only accumulates). With a ``rate``
    the gain is ``k_CL = rate N / l_max`` (capped at ``max_gain_step / dt``). The certificate's floor grows by
    ``k_CL dt phi1(k_CL lambda_min dt) * residual + arithmetic`` per step, ``residual`` the data's allowed error
    (``data_tolerance`` and ``4 (W + p + N) eps`` relative, on the residual weight) plus ``8 p eps l_max theta_bar``
    (the eigendecomposition's), ``arithmetic = 8 p eps (theta_bar + vartheta_bar + ||c||)`` (the update's).

    The transported set moves to the new basis: ``Phi_s = basis diag(decay^n) anchor`` at this sample, then
    ``basis = V``, ``decay = e^{-k_CL l dt}``, ``anchor = V^T Phi_s`` and no steps since the sample.

    ``S``, ``r``, ``A``, ``c``, ``basis``, ``decay``, ``anchor`` and ``scalars`` (:data:`THETA_UB` ...) are written in
    place, and only when everything is finite: sums that overflow leave them as they were (the certificate stays
    valid for the data it was built on) and count a dropped sample (``REJECTED_SAMPLES``). ``settings``: the
    :class:`SampleSettings`."""
    W, _, p = Y_ring.shape
    Ycal, zcal, size_z, size_Y = _window_sums(Y_ring, z_ring)
    S_new, r_new = _stacked(S, r, Ycal, zcal)
    weight = scalars[RESIDUAL_WEIGHT] + math.sqrt(np.sum(Ycal * Ycal)) * (size_z + settings.theta_bar * size_Y)
    if not (math.isfinite(np.sum(S_new)) and math.isfinite(np.sum(r_new)) and math.isfinite(weight)):
        scalars[REJECTED_SAMPLES] += 1.0
        return False
    n_samples = scalars[N_SAMPLES] + 1.0
    l, V = np.linalg.eigh(S_new)
    l_max = max(l[p - 1], 0.0)
    lam = max(l[0] - 8 * p * _EPS * l_max, scalars[LAMBDA_MIN], 0.0)
    gain = scalars[GAIN]
    if settings.rate > 0.0:
        gain = min(settings.rate * n_samples / l_max, settings.max_gain_step / settings.dt) if l_max > 0.0 else 0.0
    kh = gain * settings.dt
    A_new, c_new, decay_new = _exact_update(l, V, kh, r_new)
    rel = settings.data_tolerance + 4 * (W + p + n_samples) * _EPS
    residual = rel * weight + 8 * p * _EPS * l_max * settings.theta_bar
    arithmetic = 8 * p * _EPS * (settings.theta_bar + settings.vartheta_bar + math.sqrt(np.sum(c_new * c_new)))
    floor_increment = kh * phi1(kh * lam) * residual + arithmetic
    if not (math.isfinite(floor_increment) and math.isfinite(np.sum(A_new)) and math.isfinite(np.sum(c_new))):
        scalars[REJECTED_SAMPLES] += 1.0
        return False
    _transport(basis, decay, anchor, int(scalars[SINCE_SAMPLE]), V)
    S[:] = S_new
    r[:] = r_new
    A[:] = A_new
    c[:] = c_new
    basis[:] = V
    decay[:] = decay_new
    scalars[RESIDUAL_WEIGHT] = weight
    scalars[N_SAMPLES] = n_samples
    scalars[LAMBDA_MIN] = lam
    scalars[CONTRACTION] = math.exp(-kh * lam)
    scalars[FLOOR_INCREMENT] = floor_increment
    scalars[GAIN] = gain
    scalars[SINCE_SAMPLE] = 0.0
    return True
