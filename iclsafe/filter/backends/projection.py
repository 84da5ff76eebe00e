r"""An exact, compiled solver for the filter's QPs: the projection onto a polytope, by least-distance programming.

The safety QP has a diagonal cost (``P = W = diag(w)`` for eq. 20, ``diag(W, rho I)`` for the relaxed QP), so
with :math:`y = D^{1/2} x` (``D = diag(P)``) it is the projection of :math:`y_0 = -D^{-1/2} q` onto a
polytope:

.. math::
    \min_y \tfrac12 \|y - y_0\|^2 \quad\text{s.t.}\quad A y \le c

(the rows ``G D^{-1/2} y <= b`` and each finite bound of the box as a row). With :math:`z = y - y_0`
this is a *least-distance program*, :math:`\min \|z\|` s.t. :math:`E z \ge f` with ``E = -A``,
``f = A y_0 - c``, which Lawson and Hanson (*Solving Least Squares Problems*, 1974, ch. 23) reduce
to one non-negative least-squares problem:

.. math::
    \min_{\lambda \ge 0} \Big\| \begin{bmatrix} E^T \\ f^T \end{bmatrix} \lambda - e_{n+1} \Big\|,
    \qquad r = \begin{bmatrix} E^T \\ f^T \end{bmatrix} \lambda - e_{n+1}.

If ``r = 0`` the rows have no common point (infeasible); otherwise :math:`z_j = -r_j / r_{n+1}` is
the minimum-norm point, and ``lambda / r_{n+1}`` (up to sign) are the rows' multipliers. The NNLS is
Lawson and Hanson's active-set algorithm (finite; each inner least-squares problem solved by
Householder QR on the passive columns), compiled, with no allocation beyond a few small arrays.
At the filter's sizes (2-7 inputs, a few to a few tens of rows) a solve takes about a microsecond,
against tens of microseconds for an interior-point solver called from Python, and its answer is
exact to round-off rather than to a solver tolerance.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..._jit import jit
from ...exceptions import ConfigurationError
from .qp_backend import QPBackend

SOLVED, INFEASIBLE, MAX_ITER = 0, 1, 2
_STATUS = {SOLVED: "solved", INFEASIBLE: "primal_infeasible", MAX_ITER: "max_iter_reached"}


@jit
def _reflect(R, y, j, count):  # type: ignore[no-untyped-def]
    """Householder step ``j`` of the QR of ``R`` ``(r, count)``, applied to the later columns and to ``y`` in place."""
    r = R.shape[0]
    norm = 0.0
    for i in range(j, r):
        norm += R[i, j] * R[i, j]
    norm = math.sqrt(norm)
    alpha = -norm if R[j, j] >= 0.0 else norm
    v0 = R[j, j] - alpha
    vnorm2 = v0 * v0 + (norm * norm - R[j, j] * R[j, j])
    if norm == 0.0 or vnorm2 <= 0.0:
        return
    for col in range(j + 1, count + 1):  # (column ``count`` is y)
        target = y if col == count else R[:, col]
        dotv = v0 * target[j]
        for i in range(j + 1, r):
            dotv += R[i, j] * target[i]
        factor = 2.0 * dotv / vnorm2
        target[j] -= factor * v0
        for i in range(j + 1, r):
            target[i] -= factor * R[i, j]
    R[j, j] = alpha


@jit
def least_squares(A, columns, count, rhs, R, y, s):  # type: ignore[no-untyped-def]
    """``argmin_s ||A[:, columns[:count]] s - rhs||`` by Householder QR (``A`` ``(r, k)``), into ``s[:count]``.
    A column dependent on the earlier ones (its pivot below ``1e-13`` of the largest column) gets ``s = 0``.
    ``R`` ``(r, >= count)`` and ``y`` ``(r,)``: scratch (the QR works on the first ``count`` columns of ``R``)."""
    r = A.shape[0]
    largest = 0.0
    for j in range(count):
        norm = 0.0
        for i in range(r):
            R[i, j] = A[i, columns[j]]
            norm += R[i, j] * R[i, j]
        largest = max(largest, math.sqrt(norm))
    y[:] = rhs
    steps = min(r, count)
    for j in range(steps):
        _reflect(R, y, j, count)
    s[:count] = 0.0
    for j in range(steps - 1, -1, -1):
        if abs(R[j, j]) > 1e-13 * max(largest, 1e-300):
            acc = y[j]
            for col in range(j + 1, steps):
                acc -= R[j, col] * s[col]
            s[j] = acc / R[j, j]


@jit
def _entering(A, residual, passive, blocked, tolerance):  # type: ignore[no-untyped-def]
    """The free column of the largest gradient ``A_j^T residual`` above ``tolerance``, or ``-1`` (optimal)."""
    r, k = A.shape
    best, t = tolerance, -1
    for j in range(k):
        if not passive[j] and not blocked[j]:
            w = 0.0
            for i in range(r):
                w += A[i, j] * residual[i]
            if w > best:
                best, t = w, j
    return t


@jit
def _step_back(x, s, columns, count, passive):  # type: ignore[no-untyped-def]
    """Move ``x`` toward the least-squares answer ``s`` until a passive entry reaches 0, and free those entries."""
    alpha = 1.0
    for c in range(count):
        j = columns[c]
        if s[c] <= 0.0:
            alpha = min(alpha, x[j] / (x[j] - s[c]))
    for c in range(count):
        j = columns[c]
        x[j] += alpha * (s[c] - x[j])
        if x[j] <= 0.0 or (s[c] <= 0.0 and x[j] <= 1e-15 * abs(s[c])):
            x[j] = 0.0
            passive[j] = False


@jit
def _passive_solve(A, rhs, x, passive, columns, t, budget, R, y, s):  # type: ignore[no-untyped-def]
    """Lawson and Hanson's inner loop after column ``t`` entered: ``(accepted, iterations)``; ``accepted`` is
    False when ``t``'s own value came out non-positive at once (round-off: it leaves again). ``R`` ``(r, k)``, ``y``
    ``(r,)``, ``s`` ``(k,)``: the least-squares solves' scratch."""
    k = x.size
    for iteration in range(budget):
        count = 0
        for j in range(k):
            if passive[j]:
                columns[count] = j
                count += 1
        least_squares(A, columns, count, rhs, R, y, s)
        lowest, entering = np.inf, 1.0
        for c in range(count):
            lowest = min(lowest, s[c])
            if columns[c] == t:
                entering = s[c]
        if iteration == 0 and entering <= 0.0:
            passive[t] = False
            return False, iteration + 1
        if lowest > 0.0:
            for c in range(count):
                x[columns[c]] = s[c]
            return True, iteration + 1
        _step_back(x, s, columns, count, passive)
    return True, budget + 1


@jit
def nnls(A, rhs, max_iter):  # type: ignore[no-untyped-def]
    """``(lambda, residual, converged)``: Lawson and Hanson's NNLS, ``min ||A lambda - rhs||`` over ``lambda >= 0``;
    ``residual = rhs - A lambda``."""
    r, k = A.shape
    x = np.zeros(k)
    passive = np.zeros(k, dtype=np.bool_)
    blocked = np.zeros(k, dtype=np.bool_)  # entered with a non-positive value: not again until x moves
    columns = np.empty(k, dtype=np.int64)
    residual = rhs.copy()
    R, y, s = np.empty((r, k)), np.empty(r), np.empty(k)  # (scratch of every least-squares solve)
    used = 0
    while True:
        t = _entering(A, residual, passive, blocked, 1e-13 * max(k, 1))
        if t < 0:
            return x, residual, True
        passive[t] = True
        accepted, iterations = _passive_solve(A, rhs, x, passive, columns, t, max_iter - used, R, y, s)
        used += iterations
        if used > max_iter:
            return x, residual, False
        if not accepted:
            blocked[t] = True
            continue
        blocked[:] = False
        for i in range(r):
            acc = rhs[i]
            for j in range(k):
                acc -= A[i, j] * x[j]
            residual[i] = acc


@jit
def _worst_row(A, c, y):  # type: ignore[no-untyped-def]
    """``max_i (A_i y - c_i)``, at least 0."""
    k, n = A.shape
    worst = 0.0
    for i in range(k):
        value = -c[i]
        for j in range(n):
            value += A[i, j] * y[j]
        worst = max(worst, value)
    return worst


@jit
def _cholesky(gram):  # type: ignore[no-untyped-def]
    """``(L, ok)`` with ``gram = L L^T``; ``ok`` False when a pivot falls below ``1e-12`` of its diagonal entry."""
    s = gram.shape[0]
    L = np.zeros((s, s))
    for a in range(s):
        for b in range(a + 1):
            acc = gram[a, b]
            for j in range(b):
                acc -= L[a, j] * L[b, j]
            if a == b and acc <= 1e-12 * max(gram[a, a], 1e-300):
                return L, False
            L[a, b] = math.sqrt(acc) if a == b else acc / L[b, b]
    return L, True


@jit
def _active_multipliers(y0, A, c, rows):  # type: ignore[no-untyped-def]
    """``(mu, ok)``: ``(A_S A_S^T) mu = A_S y0 - c_S`` by Cholesky (``S = rows``); ``ok`` False if the rows are dependent."""
    s, n = rows.size, y0.size
    gram = np.empty((s, s))
    mu = np.empty(s)
    for a in range(s):
        mu[a] = -c[rows[a]]
        for j in range(n):
            mu[a] += A[rows[a], j] * y0[j]
        for b in range(s):
            acc = 0.0
            for j in range(n):
                acc += A[rows[a], j] * A[rows[b], j]
            gram[a, b] = acc
    L, ok = _cholesky(gram)
    if not ok:
        return mu, False
    for a in range(s):  # forward, then back substitution
        for j in range(a):
            mu[a] -= L[a, j] * mu[j]
        mu[a] /= L[a, a]
    for a in range(s - 1, -1, -1):
        for j in range(a + 1, s):
            mu[a] -= L[j, a] * mu[j]
        mu[a] /= L[a, a]
    return mu, True


@jit
def polished(y0, A, c, active, y):  # type: ignore[no-untyped-def]
    """``y`` made exact on the active rows: the projection of ``y0`` onto ``{A_S y = c_S}`` (``S = active``),
    ``y0 - A_S^T mu``; kept only when every ``mu >= 0`` and no row is worse off than at ``y`` (else ``y``)."""
    n = y0.size
    rows = np.flatnonzero(active)
    if rows.size == 0 or rows.size > n:
        return y
    mu, ok = _active_multipliers(y0, A, c, rows)
    if not ok or np.any(mu < 0.0):
        return y
    out = y0.copy()
    for a in range(rows.size):
        for j in range(n):
            out[j] -= A[rows[a], j] * mu[a]
    return out if _worst_row(A, c, out) <= max(_worst_row(A, c, y), 1e-14 * (1.0 + np.abs(c).max())) else y


@jit
def ldp_matrix(A, c, y0):  # type: ignore[no-untyped-def]
    """``[E^T; f^T]`` of the least-distance program (``E = -A``, ``f = A y0 - c``), each column scaled to unit norm
    (a multiplier's scale is free); shape ``(n + 1, k)``."""
    k, n = A.shape
    aug = np.empty((n + 1, k))
    for i in range(k):
        f = -c[i]
        for j in range(n):
            f += A[i, j] * y0[j]
        norm = f * f
        for j in range(n):
            norm += A[i, j] * A[i, j]
        norm = math.sqrt(norm) if norm > 0.0 else 1.0
        for j in range(n):
            aug[j, i] = -A[i, j] / norm
        aug[n, i] = f / norm
    return aug


@jit
def project(y0, A, c, max_iter):  # type: ignore[no-untyped-def]
    """``(y, status)``: the point of ``{y : A y <= c}`` nearest ``y0`` (module docstring), or the status why not."""
    n = y0.size
    if _worst_row(A, c, y0) <= 0.0:
        return y0.copy(), SOLVED
    e = np.zeros(n + 1)
    e[n] = 1.0
    lam, residual, converged = nnls(ldp_matrix(A, c, y0), e, max_iter)
    if not converged:
        return y0.copy(), MAX_ITER
    # r = aug lam - e = -residual; feasible iff r != 0, and then r_{n+1} = -||r||^2 and z = -r_{1..n} / r_{n+1}
    if not residual[n] > 1e-14:  # (||r|| <= 1e-7: no common point, or one too far to tell from none)
        return y0.copy(), INFEASIBLE
    y = polished(y0, A, c, lam > 0.0, y0 - residual[:n] / residual[n])
    for i in range(c.size):  # an answer is returned only if it meets every row (to round-off)
        value = -c[i]
        for j in range(n):
            value += A[i, j] * y[j]
        if value > 1e-9 * (1.0 + abs(c[i])):
            return y0.copy(), INFEASIBLE
    return y, SOLVED


@jit
def solve_diagonal(d, q, G, b, lb, ub, max_iter):  # type: ignore[no-untyped-def]
    """``(x, status)`` of ``min 1/2 x^T diag(d) x + q^T x`` s.t. ``G x <= b``, ``lb <= x <= ub`` (``d > 0``)."""
    rows, n = G.shape
    root = np.sqrt(d)
    y0 = np.empty(n)
    for j in range(n):
        y0[j] = -q[j] / root[j]
    bounded = 0
    for j in range(n):
        bounded += int(math.isfinite(lb[j])) + int(math.isfinite(ub[j]))
    A = np.zeros((rows + bounded, n))
    c = np.empty(rows + bounded)
    for i in range(rows):
        for j in range(n):
            A[i, j] = G[i, j] / root[j]
        c[i] = b[i]
    at = rows
    for j in range(n):
        if math.isfinite(ub[j]):
            A[at, j] = 1.0
            c[at] = ub[j] * root[j]
            at += 1
        if math.isfinite(lb[j]):
            A[at, j] = -1.0
            c[at] = -lb[j] * root[j]
            at += 1
    y, status = project(y0, A, c, max_iter)
    x = np.empty(n)
    for j in range(n):
        x[j] = y[j] / root[j]
    return x, status


class ProjectionQP(QPBackend):
    """The compiled least-distance solver (module docstring) for QPs with a diagonal, positive ``P``.

    Args:
        max_iter: Inner iterations of the NNLS before it gives up (status ``max_iter_reached``).
    """

    name = "projection"

    def __init__(self, max_iter: int = 500) -> None:
        if isinstance(max_iter, bool) or not isinstance(max_iter, (int, np.integer)) or max_iter < 1:
            raise ConfigurationError(f"ProjectionQP max_iter must be a whole number >= 1, got {max_iter!r}")
        self.max_iter = int(max_iter)
        self._d = np.ones(0)

    def setup(self, P: NDArray[np.float64]) -> None:
        P = np.asarray(P, dtype=float)
        d = np.diag(P).copy() if P.ndim == 2 and P.shape[0] == P.shape[1] else np.zeros(0)
        if P.ndim != 2 or P.shape[0] != P.shape[1] or np.any(P != np.diag(d)) or not np.all(d > 0.0) or not np.all(np.isfinite(d)):
            raise ConfigurationError(
                f"the 'projection' solver needs a diagonal cost matrix with positive entries, got P={P.tolist()}; "
                "use solver='piqp' (or another qpsolvers solver) for a general P"
            )
        super().setup(P)
        self._d = d

    def spawn(self) -> ProjectionQP:
        return ProjectionQP(self.max_iter)

    def for_relaxed(self) -> QPBackend:
        """PIQP: the relaxed QP's slacks are as large as the rows' misses (``1e9`` for rows no input meets), far beyond
        the distances least-distance programming resolves (its residual shrinks as ``1 / distance^2``)."""
        from .persistent_piqp import PersistentPiqp

        return PersistentPiqp()

    def solve(self, q, G, b, lb, ub):  # type: ignore[no-untyped-def]
        x, status = solve_diagonal(self._d, q, np.ascontiguousarray(G, dtype=float), b, lb, ub, self.max_iter)
        if status == SOLVED:
            return x, "solved"
        return None, _STATUS[int(status)]
