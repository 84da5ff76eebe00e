r"""Rows that also survive a change of the parameters the estimator has not seen yet (the safety filter's ``guard_changes``).

The filter's rows promise ``psi_i' <= T_i`` for every ``theta`` its mode allows (for ``icl`` the certificate's set).
If the truth jumps during the step (a payload grasped) to some ``theta'`` of ``Theta`` outside that set, the promise
is void for that step, and the estimator can only see the change in the step's own data, after it. A row riding its
barrier (``H ~ 0``) then crosses it by about ``dt^2`` times the change's unforeseen acceleration.

For the lifted rows (:mod:`iclsafe.dynamics.euler_lagrange_rows`, section 1), ``(1 + lambda dt) H(q') = H(q) + dt
psi'``, so the step ends inside the barrier exactly when ``psi' <= X := -H(q)/dt`` (the rows' :attr:`crossing`).
The robust rows of the same step, built at the same input ``u`` over the whole of ``Theta``, bound ``psi'(theta) - T``
from above for every ``theta`` of ``Theta`` by ``a_r^T u + sigma_Theta(phi_r) + c_r`` (``sigma_Theta`` the support
function), so the *one-step row*

.. math::  j(u) = a_r^T u + \sigma_\Theta(\phi_r) + c_r + T - X \;\le\; 0

keeps ``H(q') <= 0`` whatever ``theta'`` of ``Theta`` the step runs with. Each guarded row is the larger of the
mode's row and its one-step row at the input it is built for (both convex in ``u``, so the larger is too, and its
tangent is the larger one's): the filter's model, exact check and search then treat it as any row (a one-step row
is stored with ``phi = 0``, the support folded into ``c``, ``target = X`` and the robust rows' ``psi_next`` and
``remainder``). Every step is guarded, so are the steps between a change and the first data the certificate cannot
explain (the self-check restarts it there: on the change's own step when the certificate is tight, some steps later
while it is still wide enough to hold the new truth's data); a guarded step may be infeasible where the robust
rows have no room (a non-finite robust remainder makes every one so).

The one-step row is far looser than the mode's row except within a few steps' travel of a barrier; there it keeps
the state about ``dt`` times the robust rows' spread of ``psi'`` away from the barrier (at rest, ``dt^2`` times the
largest unforeseen acceleration). The cost: the rows built twice per input.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from ..rows import ConstraintRows, StepRows
from ..exceptions import ConfigurationError
from ..parameters import Box, ParameterSet


class GuardedStepRows(StepRows):
    """Each row of ``rows`` or its one-step row over ``Theta``, whichever is larger at the input (module docstring).

    Args:
        rows: The step's rows for the filter's mode.
        robust: The same step's rows over the whole of ``Theta`` (built with the robust context).
        parameter_set: ``Theta``.
        bound: ``theta_con`` of the filter's mode for a stack of ``phi`` (shape ``(d, p)`` to ``(d,)``): it decides
            which of the two rows is larger.

    Raises:
        ConfigurationError: The rows do not say where their barrier is crossed (:attr:`StepRows.crossing` is ``None``:
            rows that are not lifted, e.g. the regressor form's).
    """

    def __init__(
        self, rows: StepRows, robust: StepRows, parameter_set: ParameterSet, bound: Callable[[NDArray[np.float64]], NDArray[np.float64]],
    ) -> None:
        if rows.crossing is None:
            raise ConfigurationError(
                f"guard_changes needs rows that say where their barrier is crossed (the lifted rows of a MuJoCo model); "
                f"{type(rows).__name__} does not"
            )
        self.rows, self.robust, self.parameter_set, self.bound = rows, robust, parameter_set, bound
        self.h, self.psi, self.target, self.crossing = rows.h, rows.psi, rows.target, rows.crossing
        self._box = parameter_set.bounding_box() if type(parameter_set) is Box else None

    def one_step(self, u: NDArray[np.float64]) -> tuple[ConstraintRows, NDArray[np.float64], NDArray[np.float64]]:
        """The robust rows at ``u`` and the one-step rows' ``(c, c_u)`` there: ``j(u) = a_r^T u + c`` (``phi = 0``), ``c_u``
        the slope of ``sigma_Theta(phi_r(u))`` and of ``c_r`` in ``u`` (for a box; only ``c_r``'s otherwise)."""
        r = self.robust.at(u)
        assert self.crossing is not None
        phi = np.asarray(r.phi, dtype=float)
        c = r.c + self.parameter_set.support(phi) + r.target - self.crossing
        c_u = np.zeros_like(r.a) if r.c_u is None else np.array(r.c_u, dtype=float)
        if r.phi_u is not None and self._box is not None:
            vertex = np.where(phi > 0.0, self._box[1], self._box[0])  # where sigma_Box(phi) is reached, per row
            c_u += np.einsum("ijm,ij->im", r.phi_u, vertex)
        return r, c, c_u

    def at(self, u: NDArray[np.float64]) -> ConstraintRows:
        rows = self.rows.at(u)
        r, c_j, c_u_j = self.one_step(u)
        one_step = r.a @ u + c_j
        with np.errstate(invalid="ignore"):  # a non-finite row stays in, whichever it is: the filter reports it as a fault
            larger = (one_step > rows.a @ u + self.bound(rows.phi) + rows.c) | np.isnan(one_step)
        if not larger.any():
            return rows
        a, phi, c = rows.a.copy(), rows.phi.copy(), rows.c.copy()
        a[larger], phi[larger], c[larger] = r.a[larger], 0.0, c_j[larger]
        phi_u = None if rows.phi_u is None else rows.phi_u.copy()
        if phi_u is not None:
            phi_u[larger] = 0.0
        c_u = np.zeros_like(a) if rows.c_u is None else rows.c_u.copy()
        c_u[larger] = c_u_j[larger]
        assert self.crossing is not None
        target, remainder = np.array(rows.target, dtype=float), np.array(rows.remainder, dtype=float)
        target[larger], remainder[larger] = self.crossing[larger], r.remainder[larger]
        psi_next = rows.psi_next
        if psi_next is not None and r.psi_next is not None:
            psi_next = np.array(psi_next, dtype=float)
            psi_next[larger] = r.psi_next[larger]
        return rows._replace(a=a, phi=phi, c=c, phi_u=phi_u, c_u=c_u, target=target, psi_next=psi_next, remainder=remainder)
