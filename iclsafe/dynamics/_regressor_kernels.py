r"""The paper form's rows (:mod:`~iclsafe.dynamics.regressor_rows`) compiled, for the row contract.

:class:`~iclsafe.dynamics.regressor_rows.RegressorStepRows` builds a step's rows from these kernels, and where every
class-K function of the builder is built in they are registered with the compiled row contract
(:mod:`iclsafe.rows.compiled`): the filter's one-call step (:func:`~iclsafe.filter._step_kernel.whole_step`) then
builds the paper form's rows inside compiled code too, with the numbers the per-step Python path builds.

The state is ``x`` ``(n,)`` and the barriers are written in it (their Jacobian is the identity), so one step's rows
need only the dynamics' ``x``, ``Y = Y(x, t)`` ``(n, p)``, ``g = g(x)`` ``(n, m)`` and ``dt`` at the last update
(:class:`RegressorState`, the dynamics' own buffers), and the builder's barrier table
(:class:`~iclsafe.dynamics._rows_kernels.RowTable`; one set per row of its ``set_table``, every set of dimension
``n`` from coordinate 0).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .._jit import jit
from ..rows.compiled import RowArrays, register_compiled_rows
from ._dynamics_kernels import euler_step
from ._rows_kernels import RowTable, discrete_targets, regressor_assemble, set_rows, set_values


class RegressorState(NamedTuple):
    """The dynamics at the last update: the state ``x`` ``(n,)``, ``Y(x, t)`` ``(n, p)``, ``g(x)`` ``(n, m)`` and the
    step ``dt`` [s]."""

    x: np.ndarray
    Y: np.ndarray
    g: np.ndarray
    dt: float


class RegressorPrepare(NamedTuple):
    """:func:`regressor_prepare`'s inputs: the barrier table and the :class:`RegressorState` (buffers filled in place
    at each update)."""

    table: RowTable
    state: RegressorState


class RegressorAt(NamedTuple):
    """:func:`regressor_rows`' inputs after ``u``, for one step: the step's own copy of the state, the table, ``h`` and
    ``target`` ``(d,)``, the reference parameters ``theta_ref`` ``(p,)`` and the ``spread`` ``E``
    (:func:`regressor_spread`)."""

    state: RegressorState
    table: RowTable
    h: np.ndarray
    target: np.ndarray
    theta_ref: np.ndarray
    spread: float


@jit
def regressor_spread(Y, deviation, deviation_norm):  # type: ignore[no-untyped-def]
    """``E >= ||Y (theta - theta_ref)||`` for every ``theta`` with ``|theta_j - theta_ref_j| <= deviation_j`` and
    ``||theta - theta_ref|| <= deviation_norm``: ``min(sum_j ||Y_j|| deviation_j, ||Y||_F deviation_norm)`` (the
    first alone where the norm bound is infinite); ``Y_j`` the columns of ``Y`` ``(n, p)``."""
    n, p = Y.shape
    by_coordinate, frobenius = 0.0, 0.0
    for j in range(p):
        column = 0.0
        for i in range(n):
            column += Y[i, j] * Y[i, j]
        frobenius += column
        by_coordinate += math.sqrt(column) * deviation[j]
    if not math.isfinite(deviation_norm):
        return by_coordinate
    return min(by_coordinate, math.sqrt(frobenius) * deviation_norm)


@jit
def regressor_values(table, x, out):  # type: ignore[no-untyped-def]
    """``h_i(x) + margin`` of every row of ``table`` (:class:`~iclsafe.dynamics._rows_kernels.RowTable`) into
    ``out`` ``(d,)``."""
    set_table = table.set_table
    for s in range(set_table.shape[0]):
        r0, r1 = int(set_table[s, 0]), int(set_table[s, 1])
        set_values(table.kind[r0:r1], table.params[r0:r1], x, set_table[s, 4], out[r0:r1])


@jit
def regressor_prepare(prepare, theta_ref, deviation, deviation_norm, theta_lower):  # type: ignore[no-untyped-def]
    """The step's rows before the input (``prepare``: :class:`RegressorPrepare`): ``(h, psi, target, x, at)``, ``psi = h``
    (relative degree 1), ``target = min(h - dt gamma(h), 0)`` (no cap where ``h > 0``), ``at`` the step's
    :class:`RegressorAt` (its own copy of the state)."""
    table, shared = prepare
    state = RegressorState(shared.x.copy(), shared.Y.copy(), shared.g.copy(), shared.dt)
    n = table.kind.size
    h = np.empty(n)
    regressor_values(table, state.x, h)
    target = np.empty(n)
    discrete_targets(h, h, table.gamma_kind, table.gamma_gain, state.dt, False, target)
    spread = 0.0 if not (deviation_norm > 0.0 or np.any(deviation > 0.0)) else regressor_spread(state.Y, deviation, deviation_norm)
    return h, h, target, state.x, RegressorAt(state, table, h, target, theta_ref.copy(), spread)


@jit
def regressor_rows(u, at):  # type: ignore[no-untyped-def]
    """The rows at the input ``u`` (:class:`~iclsafe.rows.compiled.RowArrays`; ``at``: :class:`RegressorAt`): every
    barrier linearised at the reference step ``x_0' = x + dt (Y theta_ref + g u)``, its second-order remainder bounded
    over the ball of radius ``dt E`` there (unknown parameters only), then
    :func:`~iclsafe.dynamics._rows_kernels.regressor_assemble`. The rows' slopes in ``u`` are zero (the paper
    form's ``phi`` and ``c`` do not move with ``u`` beyond ``a``)."""
    state, table, h, target, theta_ref, spread = at
    x, Y, g, dt = state
    n, k = table.kind.size, x.size
    x1 = euler_step(x, Y, g, theta_ref, u, dt)
    h1, grad1, curvature = np.empty(n), np.empty((n, k)), np.zeros(n)
    eye = np.eye(k)
    set_table = table.set_table
    for s in range(set_table.shape[0]):
        r0, r1 = int(set_table[s, 0]), int(set_table[s, 1])
        set_rows(table.kind[r0:r1], table.params[r0:r1], x1, eye, set_table[s, 4], dt * spread, 0.0, spread > 0.0, h1[r0:r1],
                 grad1[r0:r1], curvature[r0:r1])
    a, phi, c, psi_next = regressor_assemble(u, h, target, h1, grad1, curvature, Y, g, theta_ref, dt)
    p, m = Y.shape[1], g.shape[1]
    return RowArrays(a, phi, c, curvature / dt, psi_next, np.zeros((n, p, m)), np.zeros((n, m)))


@jit
def regressor_rows_usable(prepare, theta_lower):  # type: ignore[no-untyped-def]
    """The paper form's rows can be built for any parameters (its layout has no parameter that must stay positive)."""
    return True


register_compiled_rows(RegressorPrepare, RegressorAt, regressor_prepare, regressor_rows, regressor_rows_usable)
