r"""Rows over a parameter box built at the vertices of its damping box: as tight as the box in the dampings.

The rows of :mod:`iclsafe.dynamics.euler_lagrange_rows` linearise the step in ``theta`` at one reference and bound
the rest by a series in ``M_r^{-1} dt Delta_D``. On an arm with little armature ``dt D`` is comparable to a wrist's
inertia, the series is not small, and the rows over a wide damping box are far above the true worst case (infeasible
from rest where one input meets every target for every vertex of the box). These rows avoid the series.

Notation as in :mod:`~iclsafe.dynamics.euler_lagrange_rows`: ``theta = [s, d_1, ..., d_k]`` (total mass, dampings of
the uncertain joints), MuJoCo's Euler step ``M_e(theta) a = B u + f - s cbar - D(d) v``, ``M_e = s Mbar + N_f + I dt
D(d)``, ``v' = v + dt a``, ``q' = q + dt v'``; the lifting ``psi' = ((1 + lambda dt) H(q') - H(q)) / dt`` must end at
most at the target ``T``.

**Fact 1: each damping is linear-fractional.** With ``s`` and the other dampings fixed, ``d_j`` enters ``M_e`` as the
rank-one update ``I dt d_j e_j e_j^T`` and the right side as ``-d_j v_j e_j``. By Sherman-Morrison every component of
``a``, hence of ``q'``, is ``(alpha + beta d_j) / (1 + gamma d_j)`` with ``gamma = I dt (M_0^{-1})_jj >= 0``: monotone
in ``d_j`` on ``d_j >= 0``. A function monotone in each coordinate separately is largest over a box at one of its
vertices (move one coordinate at a time to its better end). Applied to every linear functional ``l^T q'``: at a fixed
mass, ``q'(s, d)`` lies in the convex hull of the ``2^k`` vertex configurations ``q'(s, d_v)``.

**Fact 2: the barrier between the vertices.** Let every reachable ``q'`` and every vertex configuration ``x_v`` lie in a
box of centre ``c`` and half-widths ``w`` (below), and ``R`` bound the second-order remainder of ``H`` about ``c`` over
that box: ``|H(c + D) - H(c) - g_c^T D| <= R`` for ``|D_j| <= w_j``. By Fact 1 (at a fixed mass)
``g_c^T (q' - c) <= max_v g_c^T (x_v - c)``, so ``H(q') <= H(c) + max_v g_c^T (x_v - c) + R <= max_v H(x_v) + 2 R``:

.. math::  \psi'(s, d) \le \max_v \psi'(s, d_v) + \rho, \qquad \rho = 2 (1 + \lambda dt)\,R / dt.

**Fact 3: with no fixed inertia, the mass is a vertex parameter too.** Dividing the step by ``s``,
``(Mbar + N_f / s + I dt D(d / s)) a = (B u + f) / s - D(d / s) v - cbar``. Where ``N_f = 0`` (no armature, no
implicit known damping: the arms that ship none) this is, in ``mu = 1/s`` and ``beta = d / s``, affine in ``mu`` and
linear-fractional in each ``beta_j`` (Fact 1's rank-one form): monotone in each. The box ``[1/s_hi, 1/s_lo] x
prod_j [d_lo_j / s_hi, d_hi_j / s_lo]`` holds ``(1/s, d/s)`` of every ``theta`` of the box, so ``q'`` lies in the hull
of the next configurations at its ``2^(k+1)`` vertices, the models ``theta_v = (1/mu_v, beta_v / mu_v)``: the mass
``s_lo`` with dampings ``d_lo s_lo / s_hi`` or ``d_hi``, and ``s_hi`` with ``d_lo`` or ``d_hi s_hi / s_lo``: a damping
range wider by ``s_hi / s_lo`` in exchange for no mass remainder at all, so the mass interval is split into
:data:`RATIO_PIECES` pieces of equal ratio (``(1.25/0.8)^(1/8) = 1.057`` for a mass known to -20 %/+25 %), each with
its own vertices and hull. Each vertex's row is the exact row of that model, ``R_v = s_v (psi'(theta_v) - T)``, and the
row is ``max_v (R_v + s_v rho)`` over every piece.

**Otherwise the mass stays in the rows' own form.** It is not linear-fractional once ``N_f`` or ``I dt D`` is not zero. At
each damping vertex ``d_v`` the rows of :mod:`~iclsafe.dynamics.euler_lagrange_rows` with ``theta_ref = (s_ref, d_v)``
and deviation ``(delta_s, 0, ..., 0)`` bound ``s (psi'(s, d_v) - T)`` for every ``s`` of ``[s_lo, s_hi] = s_ref -+
delta_s``, with a remainder of second order in ``delta_s`` alone (no damping series):

.. math::  R_v(u) = a_v^T u + \phi_{v,s} s^* + \phi_{v,d}^T d_v + c_v \ \ge\ s\,(\psi'(s, d_v) - T),

``s^*`` the end of the mass interval where ``phi_{v,s} s`` is largest (exact at the input the rows are built for, the
first-order model in ``u`` elsewhere, as every row). **The row** is

.. math::  W(u) = \max_v R_v(u) + s_{hi}\,\rho \le 0 .

If it holds, every ``R_v <= -s_hi rho <= 0``, so ``psi'(s, d_v) - T <= R_v / s <= -rho`` and, by Fact 2,
``psi'(s, d) <= T`` for every ``theta`` of the box. (Quantitatively: ``psi'(theta) - T <= W / s_hi`` where
``W <= 0``, ``<= W / s_lo`` elsewhere.) It is stored with ``phi = 0`` (the vertex folded into ``c``), the largest
vertex's ``a``, ``psi_next`` and remainder plus ``s_hi rho``, and ``c_u`` its slope through ``phi_u``.

**R.** Every reachable ``q'`` and every ``x_v`` lie in the box ``[lo, hi]`` that holds each vertex's reach
``q_1v -+ delta_v`` (``q_1v`` the vertex's predicted next configuration, ``delta_v`` the rows' bound on the true one's
distance from it over the mass interval); ``c`` is its centre and ``w = (hi - lo) / 2``. ``R`` is the rows' own
curvature bound ``min((G_2 d_1^2 + G_1 d_2)/2, 2 G_1 d_1)`` at ``c`` for joint displacements ``w``
(:meth:`EulerLagrangeStepRows.barriers_at`: the coordinates' kinematic bounds ``d_n`` along rays from ``c``, for a
chain from the point's distance to each hinge axis at ``c`` (:func:`~iclsafe.barriers.coordinates.local_chain_bounds`:
a wrist spun about an axis through the hand moves it little), the barrier's derivative bounds ``G_n`` over the ball of
radius ``d_1`` about ``y(c)``). ``R`` is of order the square of the vertices' spread of the next configuration (``dt^2`` times the spread of
their accelerations, plus the mass interval's share): these rows are as tight as the box but for that.

Cost: ``2^k`` builds of the rows per input (one per damping vertex) and one curvature pass; the safety filter uses
them only on steps its mode's rows find infeasible (:class:`~iclsafe.filter.least_rows.LeastStepRows`).
"""

from __future__ import annotations

import itertools
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from .rows import BoundContext, ConstraintRows, StepRows

if TYPE_CHECKING:
    from .euler_lagrange_rows import EulerLagrangeStepRows

MASS_PIECES = 4
"""Pieces the mass interval is split into where the model has fixed inertia: each piece's rows have a mass remainder and
a curvature term between the vertices that shrink with the square of its width (the Panda with armature 0 and its wrist
dampings uncertain, robust, 2 s: 0 infeasible steps with 4 pieces, 816 with the mode's rows alone)."""

RATIO_PIECES = 8
"""Pieces of equal ratio the mass interval is split into where the model has no fixed inertia (Fact 3): each widens the
damping box by its ratio, ``(1.25/0.8)^(1/8) = 1.057`` (measured on gen3, robust, 30 s: 1 piece 851 infeasible steps,
4 pieces 232, 8 pieces 145; each piece costs ``2^(k+1)`` row builds per input on step 5's steps)."""


def damping_vertices(context: BoundContext) -> list[NDArray[np.float64]]:
    """The vertices ``theta_v = (s_ref, d_v)`` of the context's damping box, shape ``(p,)`` each (a damping with no
    deviation is one value, not two)."""
    ref, deviation = np.asarray(context.theta_ref, dtype=float), np.asarray(context.deviation, dtype=float)
    axes = [(r - w, r + w) if w > 0.0 else (r,) for r, w in zip(ref[1:], deviation[1:])]
    return [np.array([ref[0], *d]) for d in itertools.product(*axes)]


class VertexStepRows(StepRows):
    """The rows of one step over the context's box from its damping vertices (module docstring).

    Args:
        base: The step's rows for ``context`` (their barrier state is shared; their own context is the hull's).
        context: The box: ``theta_ref -+ deviation``.
        mass_pieces: Pieces of the mass interval where the model has fixed inertia (armature, implicit known damping).
        ratio_pieces: Pieces of equal ratio of the mass interval where it has none (Fact 3).
    """

    def __init__(
        self, base: "EulerLagrangeStepRows", context: BoundContext, *, mass_pieces: int = MASS_PIECES, ratio_pieces: int = RATIO_PIECES,
    ) -> None:
        deviation = np.asarray(context.deviation, dtype=float)
        dyn = base.builder.dynamics
        self.vertices = damping_vertices(context)
        # (steps, their mass intervals (s_lo, s_hi) each, the hull's rows): one group per piece of the mass interval
        self._groups_of: list[tuple[list["EulerLagrangeStepRows"], list[tuple[float, float]], "EulerLagrangeStepRows"]] = []
        if deviation[0] > 0.0 and not np.any(dyn.fixed_inertia):
            s_lo, s_hi = float(context.theta_ref[0] - deviation[0]), float(context.theta_ref[0] + deviation[0])
            n = max(1, int(ratio_pieces))
            ends = s_lo * (s_hi / s_lo) ** (np.arange(n + 1) / n)  # equal ratios
            self._groups_of.extend(self._ratio_vertices(base, context, float(a), float(b)) for a, b in zip(ends[:-1], ends[1:]))
        else:
            self._groups_of.extend(self._mass_pieces(base, context, max(1, int(mass_pieces)) if deviation[0] > 0.0 else 1))
        self._last: tuple | None = None  # type: ignore[type-arg]
        builder = base.builder
        self._scale = (1.0 + builder._lift * dyn.dt) / dyn.dt  # psi per unit of H at the next configuration
        self.h, self.psi, self.target, self.crossing, self.y = base.h, base.psi, base.target, base.crossing, base.y

    def _ratio_vertices(self, base: "EulerLagrangeStepRows", context: BoundContext, s_lo: float, s_hi: float) -> tuple:  # type: ignore[type-arg]
        """No fixed inertia: the exact rows at the vertices of the box of ``(1/s, d/s)`` over the masses ``[s_lo, s_hi]``
        (module docstring, Fact 3)."""
        ref, deviation = np.asarray(context.theta_ref, dtype=float), np.asarray(context.deviation, dtype=float)
        d_lo, d_hi = ref[1:] - deviation[1:], ref[1:] + deviation[1:]
        steps, masses = [], []
        for s in (s_lo, s_hi):
            axes = [(lo * s / s_hi, hi * s / s_lo) if w > 0.0 else (r * s / s_hi, r * s / s_lo) if r != 0.0 else (0.0,)
                    for lo, hi, r, w in zip(d_lo, d_hi, ref[1:], deviation[1:])]
            for d in itertools.product(*axes):
                theta = np.array([s, *d])
                steps.append(base.with_context(BoundContext(theta, np.zeros_like(theta), 0.0, theta)))
                masses.append((s, s))
        return steps, masses, base

    def _mass_pieces(self, base: "EulerLagrangeStepRows", context: BoundContext, pieces: int) -> list[tuple]:  # type: ignore[type-arg]
        """Fixed inertia: each damping vertex's rows over ``pieces`` equal pieces of the mass interval (the mass in the
        rows' own form, its remainder second order in the piece's half-width)."""
        ref, deviation = np.asarray(context.theta_ref, dtype=float), np.asarray(context.deviation, dtype=float)
        half = deviation[0] / pieces
        s_floor = float(context.theta_lower[0])
        out = []
        for p in range(pieces):
            s_mid = float(ref[0] - deviation[0] + (2 * p + 1) * half)
            lower = max(s_floor, s_mid - half)
            mass_only = np.zeros_like(deviation)
            mass_only[0] = half
            steps = [base.with_context(BoundContext(np.r_[s_mid, v[1:]], mass_only, float(half), np.r_[lower, v[1:]]))
                     for v in self.vertices]
            hull = base.with_context(BoundContext(np.r_[s_mid, ref[1:]], np.r_[half, deviation[1:]],
                                                  float(np.hypot(half, np.linalg.norm(deviation[1:]))),
                                                  np.r_[lower, context.theta_lower[1:]]))
            out.append((steps, [(s_mid - half, s_mid + half)] * len(steps), hull))
        return out

    def planes(self, u: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
        """Every piece's and vertex's row at ``u`` (the curvature between the vertices included) as planes in the input:
        ``(A, value, row)``, the plane ``j`` of barrier ``row[j]`` is ``value_j + A_j^T (u' - u)``, shapes ``(P, m)``,
        ``(P,)``, ``(P,)`` with ``P = pieces x vertices x rows``. Their largest per barrier is :meth:`at`'s row; a QP on all
        of them at once sees every vertex (the largest alone shows only one tangent per build)."""
        groups = self._groups(u)
        A = np.concatenate([g[1] + g[2] for g in groups])
        value = np.concatenate([g[0] for g in groups])
        row = np.tile(np.arange(groups[0][0].size), len(groups))
        return A, value, row

    def at(self, u: NDArray[np.float64]) -> ConstraintRows:
        u = np.ascontiguousarray(u, dtype=float)
        groups = self._groups(u)
        value, a, c_u, remainder, psi_next = (None if x is None else np.array(x, dtype=float) for x in groups[0])
        assert value is not None and a is not None and c_u is not None and remainder is not None
        for g in groups[1:]:
            larger = g[0] > value
            value[larger], a[larger], c_u[larger], remainder[larger] = g[0][larger], g[1][larger], g[2][larger], g[3][larger]
            if psi_next is not None and g[4] is not None:
                psi_next[larger] = g[4][larger]
        return ConstraintRows(
            a=a, phi=np.zeros((a.shape[0], self.vertices[0].size)), c=value - a @ u, h=self.h, psi=self.psi,
            y=self.y, target=self.target, remainder=remainder, psi_next=psi_next, phi_u=None, c_u=c_u, u_lin=u,
        )

    def _groups(self, u: NDArray[np.float64]) -> list[tuple]:  # type: ignore[type-arg]
        """``(W_pv, a_v, c_u, remainder + s_hi rho, psi_next)`` per row, for every piece ``p`` of the mass interval and
        damping vertex ``v`` at ``u`` (module docstring), cached for the last ``u``."""
        u = np.ascontiguousarray(u, dtype=float)
        if self._last is not None and np.array_equal(self._last[0], u):
            return self._last[1]
        groups: list[tuple] = []  # type: ignore[type-arg]
        for steps, masses, hull in self._groups_of:
            lo = hi = None
            found = []
            for step, (s_lo, s_hi) in zip(steps, masses):
                r, q1, delta = step.at_with_reach(u)
                theta = np.repeat(step.context.theta_ref[None, :], r.a.shape[0], axis=0)  # each row's end of the mass interval
                theta[:, 0] = np.where(r.phi[:, 0] > 0.0, s_hi, s_lo)
                value = r.a @ u + np.einsum("ij,ij->i", r.phi, theta) + r.c
                c_u = np.zeros_like(r.a) if r.c_u is None else np.array(r.c_u, dtype=float)
                if r.phi_u is not None:
                    c_u += np.einsum("ijm,ij->im", r.phi_u, theta)
                found.append((value, r.a, c_u, np.asarray(r.remainder, dtype=float), r.psi_next, s_hi))
                lo = q1 - delta if lo is None else np.minimum(lo, q1 - delta)
                hi = q1 + delta if hi is None else np.maximum(hi, q1 + delta)
            assert lo is not None and hi is not None
            _, _, curvature = hull.barriers_at(0.5 * (lo + hi), 0.5 * (hi - lo), local=True)
            rho = 2.0 * self._scale * curvature  # the barrier's curvature about the hull's centre, in psi
            groups.extend((value + s_hi * rho, a, c_u, remainder + s_hi * rho, psi_next) for value, a, c_u, remainder, psi_next, s_hi in found)
        self._last = (u.copy(), groups)
        return groups
