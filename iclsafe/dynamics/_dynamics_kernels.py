"""Compiled per-step kernels of the dynamics forms (same maths as their docstrings).

:class:`~iclsafe.dynamics.EulerLagrangeDynamics`: ``inverse_dynamics``, ``u = B^+ (M_e(theta) qddot + s cbar + D(d) v
- f)`` with ``M_e = s Mbar + fixed + I h diag(D(d))``; ``icl_increment``: the data ``(Y_k, z_k)`` of one Euler step.
They are the only implementation: the tests check them against MuJoCo's own step (``tests/test_icl_identity.py``)
and against their source run as Python (``NUMBA_DISABLE_JIT=1``, ``tests/test_compiled_reference.py``).

The paper form (:class:`~iclsafe.dynamics.RegressorDynamics`, :class:`~iclsafe.plants.EulerPlant`): ``euler_step``,
``x + dt (Y theta + g u)`` (the plant's step, and the rows' at ``theta_ref``); ``regressor_inverse``, ``g^+ (command
- Y theta)``; ``regressor_increment``, the data ``(dt Y, x' - x - dt g u)``. The per-step path and the compiled chunks
both call them.
"""

from __future__ import annotations

import numpy as np
from .._jit import jit
from .._linalg import mv


@jit
def inverse_dynamics(theta, Mbar, fixed, implicit_dt, dofs, cbar, v, f_known, B_pinv, command):  # type: ignore[no-untyped-def]
    n = Mbar.shape[0]
    s = theta[0]
    d = np.zeros(n)
    for k in range(dofs.size):
        d[dofs[k]] = theta[1 + k]
    tau = np.empty(n)
    for i in range(n):
        acc = 0.0
        for j in range(n):
            Mij = s * Mbar[i, j] + fixed[i, j]
            if i == j:
                Mij += implicit_dt * d[i]
            acc += Mij * command[j]
        acc += s * cbar[i]
        acc += d[i] * v[i]
        tau[i] = acc - f_known[i]
    return mv(B_pinv, tau)


@jit
def icl_increment(Y, Mbar, cbar, dt, v, v_next, implicit, dofs, hB, u, f_known, fixed):  # type: ignore[no-untyped-def]
    """Fills ``Y`` (n, p) in place and returns ``z`` (n,)."""
    n = Mbar.shape[0]
    dv = np.empty(n)
    for i in range(n):
        dv[i] = v_next[i] - v[i]
    p = Y.shape[1]
    z = np.empty(n)
    for i in range(n):
        acc = 0.0
        fix = 0.0
        for j in range(n):
            acc += Mbar[i, j] * dv[j]
            fix += fixed[i, j] * dv[j]
        Y[i, 0] = acc + dt * cbar[i]
        for j in range(1, p):
            Y[i, j] = 0.0
        hu = 0.0
        for r in range(hB.shape[1]):
            hu += hB[i, r] * u[r]
        z[i] = hu + dt * f_known[i] - fix
    for k in range(dofs.size):
        i = dofs[k]
        Y[i, 1 + k] = dt * (v_next[i] if implicit else v[i])
    return z


@jit
def servo_force(K, D, c, q, v, out):  # type: ignore[no-untyped-def]
    """``out += K q + D v + c`` (``(nv,)``): the servos' known force at ctrl 0 (:func:`~iclsafe.mjcf.servo_terms`),
    added to the passive force. The one implementation both the per-step path and the compiled chunk call."""
    n = out.size
    for i in range(n):
        acc = c[i]
        for j in range(n):
            acc += K[i, j] * q[j] + D[i, j] * v[j]
        out[i] += acc


SERVO_FORCE_INSET = 1e-9
"""The fraction of a force-limited servo's force range (plus ``|bias|``) its box keeps inside the range (:func:`servo_box`)."""


@jit
def servo_box(actuators, gain, bias, force_lower, force_upper, length, velocity, lower, upper, out_lower, out_upper):  # type: ignore[no-untyped-def]
    """:meth:`~iclsafe.mjcf.ServoForceBox.narrow`: into ``out_lower``, ``out_upper`` ``(nu,)`` the static box
    ``[lower, upper]`` with each force-limited servo ``a = actuators[k]`` narrowed to the controls whose force
    ``gain ctrl + bias`` stays strictly inside ``(force_lower, force_upper)`` (``bias = b0 + b1 length_a + b2
    velocity_a``), by ``SERVO_FORCE_INSET`` of the force range (and of ``|bias|``, for round-off); where none does, the
    static box's control nearest to them.

    Strictly: MuJoCo drops a force-limited actuator's velocity derivative from implicitfast's inertia when its force
    is *at* a limit (``force <= lo or force >= hi``, ``mjd_actuator_vel``), so an input on the closed interval's end
    would step a different inertia than the form's."""
    out_lower[:] = lower
    out_upper[:] = upper
    for k in range(actuators.size):
        a = actuators[k]
        b = bias[k, 0] + bias[k, 1] * length[a] + bias[k, 2] * velocity[a]
        inset = SERVO_FORCE_INSET * ((force_upper[k] - force_lower[k]) + abs(b))
        lo = max(lower[a], (force_lower[k] + inset - b) / gain[k])
        hi = min(upper[a], (force_upper[k] - inset - b) / gain[k])
        if lo > hi:
            lo = hi = lower[a] if hi < lower[a] else upper[a]
        out_lower[a] = lo
        out_upper[a] = hi


# ---------------------------------------------------------------- the paper form
@jit
def euler_step(x, Y, g, theta, u, dt):  # type: ignore[no-untyped-def]
    """The explicit Euler step ``x + dt (Y theta + g u)`` ``(n,)`` for ``x`` ``(n,)``, ``Y`` ``(n, p)``, ``g`` ``(n, m)``."""
    drift, push = mv(Y, theta), mv(g, u)
    out = np.empty(x.size)
    for i in range(x.size):
        out[i] = x[i] + dt * (drift[i] + push[i])
    return out


@jit
def regressor_inverse(g_pinv, Y, theta, command):  # type: ignore[no-untyped-def]
    """``g^+ (command - Y theta)`` ``(m,)``: the input whose Euler step at ``theta`` moves ``x`` at ``command``."""
    return mv(g_pinv, command - mv(Y, theta))


@jit
def regressor_increment(x, x_next, Y, g, u, dt, Y_k):  # type: ignore[no-untyped-def]
    """The ICL data of one Euler step: ``z = x_next - x - dt g u`` ``(n,)`` returned, ``Y_k = dt Y`` written into
    ``Y_k`` ``(n, p)`` (``z = Y_k theta`` to round-off)."""
    n, p = Y.shape
    for i in range(n):
        for j in range(p):
            Y_k[i, j] = dt * Y[i, j]
    push = mv(g, u)
    z = np.empty(n)
    for i in range(n):
        z[i] = x_next[i] - x[i] - dt * push[i]
    return z


@jit
def squared_norm(x):  # type: ignore[no-untyped-def]
    """``x^T x`` (in index order): the paper plant's check of its state (not finite: a fault)."""
    out = 0.0
    for i in range(x.size):
        out += x[i] * x[i]
    return out
