r"""Barrier rows for the paper form, sound for its explicit Euler step (relative degree 1).

The plant steps ``x' = x + h xdot`` with ``xdot = Y(x, t) theta + g(x) u`` constant over the step,
so ``x`` moves on the segment ``x(tau) = x + tau h xdot``. For one barrier ``B`` (plus a user
margin, default 0), Taylor with integral remainder gives exactly

.. math::  B' = B + h\,\nabla B^T\dot x + h^2 \int_0^1 (1-\tau)\,\dot x^T \nabla^2 B(x(\tau))\,\dot x\,d\tau .

**Invariance.** Enforce ``B' <= T := min(B - h gamma(B), 0)`` (the cap keeps ``B <= 0`` by induction
whatever ``h gamma`` is; for ``B > 0`` after an infeasible step, only the decay is asked).
In the continuous limit this is eq. 12, ``dB^T xdot <= -gamma(B)``.

**Curvature.** With the reference ``xdot_ref = Y theta_ref + g u_ref`` and ``eta = xdot - xdot_ref``,
``xdot^T Hs xdot = 2 (Hs xdot_ref)^T xdot - xdot_ref^T Hs xdot_ref + eta^T Hs eta + xdot^T (Hs(tau) - Hs) xdot``
(``Hs`` the Hessian at ``x``). The first two terms are linear in ``(theta, u)`` and enter the row;
``|eta^T Hs eta| <= G2 eta_max^2`` and ``|xdot^T (Hs(tau) - Hs) xdot| <= G3 tau h X^3`` with
``||eta|| <= eta_max`` (from the :class:`~iclsafe.dynamics.BoundContext`: the parameter deviation
and the input set) and ``||xdot|| <= X = ||xdot_ref|| + eta_max``. Divided by ``h``:

.. math::
    (\nabla B + h \nabla^2 B\,\dot x_{ref})^T (Y\theta + g u) + \frac{B - T}{h}
    - \frac h2 \dot x_{ref}^T\nabla^2 B\,\dot x_{ref} + \frac h2 G_2\eta_{max}^2 + \frac{h^2}{6} G_3 X^3 \le 0,

a row ``a^T u + phi^T theta + c <= 0`` that keeps ``B' <= T`` for every allowed ``theta`` and ``u``.
Half-planes (zero Hessian) give the exact discrete row.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from numpy.typing import NDArray

from ..barriers import BarrierSet
from ..exceptions import ConfigurationError
from . import _rows_kernels as K
from .euler_lagrange_rows import discrete_target
from .regressor_form import RegressorDynamics
from .rows import BoundContext, ConstraintRows, RowBuilder


class RegressorRowBuilder(RowBuilder):
    """Rows of barrier sets written in the paper-form state (module docstring for the derivation).

    Raises:
        ConfigurationError: A set has coordinates (the paper form writes barriers in ``x``)
            or the wrong dimension.
    """

    def __init__(self, dynamics: RegressorDynamics, barrier_sets: Sequence[BarrierSet], *, compiled: bool = True) -> None:
        n_states = dynamics.structure.n_states
        for bset in barrier_sets:
            if bset.coordinates is not None:
                raise ConfigurationError(
                    f"barrier set {list(bset.names)}: the paper form writes barriers in the state itself; "
                    "leave coordinates=None"
                )
            if bset.barriers[0].dim != n_states:
                raise ConfigurationError(
                    f"barrier set {list(bset.names)} has dimension {bset.barriers[0].dim}, the state {n_states}"
                )
        self.dynamics = dynamics
        self.barrier_sets = tuple(barrier_sets)
        self.names = tuple(n for s in barrier_sets for n in s.names)
        self.uncertified = tuple(b.name for s in barrier_sets for b in s.barriers if not b.linear and not b.certified)
        self._grad = np.zeros(n_states)
        self._hess = np.zeros((n_states, n_states))
        self._tables = self._compile_tables() if compiled else None

    def _compile_tables(self) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.float64], NDArray[np.bool_]] | None:
        """The kernel's tables if every barrier and class-K function is built in (exact types), else ``None``."""
        from ._rows_compiled import _BARRIERS, _CLASS_K

        if any(type(s.gamma) not in _CLASS_K or any(type(b) not in _BARRIERS for b in s.barriers) for s in self.barrier_sets):
            return None
        n = self.dynamics.structure.n_states
        set_table = np.zeros((len(self.barrier_sets), 5))
        kinds = np.zeros(self.n_rows, dtype=np.int64)
        params = np.zeros((self.n_rows, n + 1))
        linear = np.zeros(self.n_rows, dtype=np.bool_)
        row = 0
        for k, bset in enumerate(self.barrier_sets):
            set_table[k] = (row, row + len(bset), bset.margin, _CLASS_K[type(bset.gamma)], bset.gamma.gain)  # type: ignore[attr-defined]
            for barrier in bset.barriers:
                kinds[row] = _BARRIERS[type(barrier)]
                linear[row] = barrier.linear
                if kinds[row] == K.HALF_PLANE:
                    params[row, :n], params[row, n] = barrier.normal, barrier.offset  # type: ignore[attr-defined]
                elif kinds[row] == K.PARABOLA:
                    params[row, 0] = barrier.c  # type: ignore[attr-defined]
                else:
                    params[row, :n], params[row, n] = barrier.center, barrier.radius  # type: ignore[attr-defined]
                row += 1
        return set_table, kinds, params, linear

    @property
    def compiled(self) -> bool:
        """The rows go through the compiled kernel (every barrier and class-K function built in)."""
        return self._tables is not None

    def rows(self, context: BoundContext) -> ConstraintRows:
        """The rows for ``context``: compiled for built-in barriers, else :meth:`rows_reference`."""
        if self._tables is None:
            return self.rows_reference(context)
        dyn = self.dynamics
        g = dyn.input_matrix
        spread = context.u_spread
        used = (g * g).sum(axis=0) > 0.0
        if not np.all(np.isfinite(spread[used])):
            raise ConfigurationError(
                f"the rows need a bounded set of inputs, got [{context.u_lower.tolist()}, {context.u_upper.tolist()}] "
                "(the safety filter's trust region gives one)"
            )
        x = dyn.state
        set_table, kinds, params, linear = self._tables
        a, phi, c, value, psi, target, remainder = K.regressor_rows(
            x, dyn.regressor, g, context.theta_ref, context.u_ref, context.deviation, float(context.deviation_norm),
            spread, dyn.dt, set_table, kinds, params, linear,
        )
        return ConstraintRows(a=a, phi=phi, c=c, h=value, psi=psi, y=x.copy(), target=target, remainder=remainder)

    def rows_reference(self, context: BoundContext) -> ConstraintRows:
        """The rows in plain NumPy: the reference the kernel is tested against, and the path for
        barriers or class-K functions of your own."""
        dyn = self.dynamics
        h = dyn.dt
        x, Y, g = dyn.state, dyn.regressor, dyn.input_matrix
        spread = context.u_spread
        g_norms = np.linalg.norm(g, axis=0)
        used = g_norms > 0.0
        if not np.all(np.isfinite(spread[used])):
            raise ConfigurationError(
                f"the rows need a bounded set of inputs, got [{context.u_lower.tolist()}, {context.u_upper.tolist()}] "
                "(the safety filter's trust region gives one)"
            )
        xdot_ref = Y @ context.theta_ref + g @ context.u_ref
        by_coordinate = float(np.linalg.norm(Y, axis=0) @ context.deviation)
        by_norm = float(np.linalg.norm(Y)) * context.deviation_norm if np.isfinite(context.deviation_norm) else np.inf
        eta_max = min(by_coordinate, by_norm) + float(g_norms[used] @ spread[used])
        speed = float(np.linalg.norm(xdot_ref)) + eta_max
        n_rows = self.n_rows
        ntil = np.empty((n_rows, x.size))
        c = np.empty(n_rows)
        value = np.empty(n_rows)
        psi = np.empty(n_rows)
        target_all = np.empty(n_rows)
        remainder = np.zeros(n_rows)
        grad, hess = self._grad, self._hess
        i = 0
        for bset in self.barrier_sets:
            start = i
            for barrier in bset.barriers:
                value[i] = barrier.evaluate_into(x, grad, hess)
                ntil[i] = grad
                if not barrier.linear:
                    _, g2, _ = barrier.derivative_bounds(x, 0.0)
                    _, _, g3 = barrier.derivative_bounds(x, h * speed)
                    Hx = hess @ xdot_ref
                    ntil[i] += h * Hx
                    remainder[i] = 0.5 * h * g2 * eta_max**2 + (h * h / 6.0) * g3 * speed**3
                    c[i] = -0.5 * h * float(xdot_ref @ Hx)
                else:
                    c[i] = 0.0
                i += 1
            rows = slice(start, i)
            Bm = value[rows] + bset.margin
            psi[rows] = Bm
            target = discrete_target(Bm, bset.gamma(Bm), h)
            target_all[rows] = target
            c[rows] += (Bm - target) / h + remainder[rows]
        return ConstraintRows(a=ntil @ g, phi=ntil @ Y, c=c, h=value, psi=psi, y=x.copy(), target=target_all, remainder=remainder)
