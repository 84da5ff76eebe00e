r"""Each barrier's row the smaller of two sound rows at the input: the mode's rows and the box rows of the same step.

Both row sets promise the same thing for every ``theta`` the filter allows: a row ``<= 0`` at the input it is built
for keeps ``psi_i' <= T_i`` (and so ``h_i <= 0``) after the step. The mode's row with the filter's bound of its
uncertain term is ``r_i(u) = a_i^T u + theta_con_i(phi_i) + c_i``; a box row (e.g.
:class:`~iclsafe.dynamics.vertex_rows.VertexStepRows`) carries its bound in ``c`` (``phi = 0``). If the smaller of
the two is ``<= 0``, one of them is, and its promise holds: the smaller is a sound row. At each input the filter
builds rows at, each barrier takes the smaller one's coefficients (its tangent), so the filter's model, exact check
and search treat it as any row; only the rows of the input applied count, as always.

The smaller of two convex functions of ``u`` need not be convex: the tangents are still exact where they are built
and the applied input is checked by the rows built at it, so soundness is unchanged; a step may take one more
linearisation where the two cross.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from ..rows import ConstraintRows, StepRows


class LeastStepRows(StepRows):
    """Each row of ``rows`` or of ``box``, whichever is smaller at the input (module docstring).

    Args:
        rows: The step's rows for the filter's mode.
        box: Rows of the same step and targets over a box holding every ``theta`` the mode allows, their bound in ``c``.
        bound: ``theta_con`` of the filter's mode for a stack of ``phi`` (shape ``(d, p)`` to ``(d,)``).
    """

    def __init__(self, rows: StepRows, box: StepRows, bound: Callable[[NDArray[np.float64]], NDArray[np.float64]]) -> None:
        self.rows, self.box, self.bound = rows, box, bound
        self.h, self.psi, self.target, self.crossing = rows.h, rows.psi, rows.target, rows.crossing

    def at(self, u: NDArray[np.float64]) -> ConstraintRows:
        rows, box = self.rows.at(u), self.box.at(u)
        with np.errstate(invalid="ignore"):  # a non-finite row of the mode stays in: the filter reports it as a fault
            smaller = box.a @ u + box.c < rows.a @ u + self.bound(rows.phi) + rows.c
        if not smaller.any():
            return rows
        a, phi, c = rows.a.copy(), rows.phi.copy(), rows.c.copy()
        a[smaller], phi[smaller], c[smaller] = box.a[smaller], 0.0, box.c[smaller]
        phi_u = None if rows.phi_u is None else rows.phi_u.copy()
        if phi_u is not None:
            phi_u[smaller] = 0.0
        c_u = np.zeros_like(a) if rows.c_u is None else rows.c_u.copy()
        c_u[smaller] = 0.0 if box.c_u is None else box.c_u[smaller]
        remainder = np.array(rows.remainder, dtype=float)
        remainder[smaller] = box.remainder[smaller]
        psi_next = rows.psi_next
        if psi_next is not None and box.psi_next is not None:
            psi_next = np.array(psi_next, dtype=float)
            psi_next[smaller] = box.psi_next[smaller]
        return rows._replace(a=a, phi=phi, c=c, phi_u=phi_u, c_u=c_u, psi_next=psi_next, remainder=remainder)
