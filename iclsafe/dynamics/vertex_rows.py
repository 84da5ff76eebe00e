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

**The payload form** (:class:`~iclsafe.dynamics.RigidBodyRowBuilder`, ``theta = [pi, d]``, ``pi`` a body's ten
parameters): Fact 1 holds for its dampings as they are (rank-one updates of ``M_e``), so at every payload the next
configuration lies in the hull of the damping vertices'. The payload itself enters with rank up to six and keeps the
form's own rows, but not over ``Theta``'s box, which also holds inconsistent parameters (a light payload with a heavy
one's first moment): the payloads' mass range is cut into :data:`PAYLOAD_PIECES` pieces, each piece's box the ten
parameters of the consistent payloads of that mass (:meth:`~iclsafe.dynamics.PayloadSet.box`) within the context's
box, and at each damping vertex that piece's rows with deviations in ``pi`` only (its remainder over the narrower box);
their ``phi`` term is folded at the box's worst corner. These rows are ``psi' - T`` itself (row scale 1, where the
total-mass rows are ``s`` times it). Sound for every consistent payload of the context's box, not for the box's
inconsistent points (the truth is a body).

**Refinement: sub-boxes.** The box is also the union of sub-boxes, and the largest of their rows is sound for it.
With ``refine``, where a barrier's row misses at the input the rows are built at, the piece that gives it that row is
cut in four (:meth:`VertexStepRows.refine`: its mass interval halved, the damping that spreads the step most halved,
:func:`split_damping`), narrowing the hull along that joint (``R`` with the square of the width) and Fact 3's damping
widening, up to :data:`MAX_DEPTH` cuts and :data:`MAX_PIECES` pieces. The payload form's rows use it (level 1 of
:meth:`~iclsafe.dynamics.RigidBodyRowBuilder.box_rows`, tried where level 0 finds no input); the total-mass form's do
not (measured on gen3: below).

**Not used: the exact ``(s, d)`` vertices.** With ``N_f = 0`` and ``d`` fixed, the step is not affine in ``s``, but
``a(s) - L(s) = (s - s_lo)(s_hi - s) M_e(s)^{-1} Mbar delta`` exactly (``L`` the linear interpolation between the
piece's ends, ``delta = (a(s_hi) - a(s_lo)) / (s_hi - s_lo)``: both sides times ``M_e(s)`` are quadratics in ``s``
vanishing at both ends with the same leading term). Bounding that term by Cauchy-Schwarz in ``Mbar``'s metric, to avoid
Fact 3's widening, was tried on gen3 (robust, 30 s): 45 of 100 infeasible steps false by the box oracle against 8
of 145 with Fact 3, because the metric mixes the wrist's small inertia with the large accelerations of the links near the base.

**Not used for the total-mass form: refinement.** On gen3 (robust, 30 s) cutting every piece in 16 up front (32 mass
pieces, the spread damping in 4) met the box oracle's input at 5 of level 0's 8 false steps, but the run took 1000 s
(120 s) and ended with 318 infeasible steps (8 false); refining only the pieces of missed barriers ended at a joint
limit at 5.9 s after 248 infeasible steps. Where level 0 finds no input the box mostly has none either (137 of 145),
and the other answers the finer rows find lead the armature-free arm elsewhere.

Cost: ``2^k`` builds of the rows per input (one per damping vertex) and one curvature pass; the safety filter uses
them only on steps its mode's rows find infeasible (:class:`~iclsafe.filter.least_rows.LeastStepRows`). Where the
builder's sets are fused (its :meth:`~iclsafe.rows.RowBuilder.prepare` gives a compiled step), every piece's vertices
and curvature are one compiled call per input (:mod:`~iclsafe.dynamics._vertex_kernels`; on the point mass's robust
campaign episodes with infeasible steps, 2.5x faster in all); otherwise one step object per vertex, in Python. The
two are equal to rounding (``tests/test_vertex_rows.py``).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from . import _vertex_kernels as VK
from .forms import ChainForm, PayloadBoxes
from ..barriers.python_calls import raise_pending
from ..rows import BoundContext, ConstraintRows, StepRows


class _BaseBuilder(Protocol):
    @property
    def dynamics(self) -> ChainForm: ...
    @property
    def _lift(self) -> NDArray[np.float64]: ...

    def row_scale(self, theta: NDArray[np.float64]) -> float: ...


class VertexBase(Protocol):
    """What the vertex rows read of the step rows they start from (``EulerLagrangeStepRows``, ``RigidBodyStepRows``,
    whose module imports this one): the barrier state now, the rows at an input, and the same rows for another box."""

    @property
    def builder(self) -> _BaseBuilder: ...
    @property
    def context(self) -> BoundContext: ...
    @property
    def h(self) -> NDArray[np.float64]: ...
    @property
    def psi(self) -> NDArray[np.float64]: ...
    @property
    def target(self) -> NDArray[np.float64]: ...
    @property
    def crossing(self) -> NDArray[np.float64] | None: ...
    @property
    def y(self) -> NDArray[np.float64]: ...

    def with_context(self, context: BoundContext) -> "VertexBase": ...

    def at_with_reach(self, u: NDArray[np.float64]) -> tuple[ConstraintRows, NDArray[np.float64], NDArray[np.float64]]: ...

    def barriers_at(
        self, q1: NDArray[np.float64], delta: NDArray[np.float64], *, local: bool = False,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]: ...

MASS_PIECES = 4
"""Pieces the mass interval is split into where the model has fixed inertia: each piece's rows have a mass remainder and
a curvature term between the vertices that shrink with the square of its width (the Panda with armature 0 and its wrist
dampings uncertain, robust, 2 s: 0 infeasible steps with 4 pieces, 816 with the mode's rows alone)."""

RATIO_PIECES = 8
"""Pieces of equal ratio the mass interval is split into where the model has no fixed inertia (Fact 3): each widens the
damping box by its ratio, ``(1.25/0.8)^(1/8) = 1.057`` (measured on gen3, robust, 30 s: 1 piece 851 infeasible steps,
4 pieces 232, 8 pieces 145; each piece costs ``2^(k+1)`` row builds per input on step 5's steps)."""


PAYLOAD_PIECES = 8
"""Pieces of equal width the payload's mass range is split into (the payload form): each piece's box holds only the
payloads of that mass, ``m c`` and the moments in ranges proportional to it, far narrower than ``Theta``'s box, which
also holds a light payload with a heavy one's first moment."""

MAX_DEPTH = 3
"""How often refinement may cut a piece (:meth:`VertexStepRows.refine`, four pieces per cut): at most 64 pieces in place
of one, each with an eighth of its mass interval and of the spread damping's interval."""

MAX_PIECES = 64
"""The most pieces refinement makes in all (level 0 has :data:`RATIO_PIECES` or :data:`MASS_PIECES`): each costs its
vertices' row builds at every input tried, so a step whose box has no input stops refining there."""


def damping_vertices(context: BoundContext, first: int = 1) -> list[NDArray[np.float64]]:
    """The vertices ``theta_v = (theta_ref[:first], d_v)`` of the context's damping box (the dampings are
    ``theta[first:]``), shape ``(p,)`` each (a damping with no deviation is one value, not two)."""
    ref, deviation = np.asarray(context.theta_ref, dtype=float), np.asarray(context.deviation, dtype=float)
    axes = [(r - w, r + w) if w > 0.0 else (r,) for r, w in zip(ref[first:], deviation[first:])]
    return [np.array([*ref[:first], *d]) for d in itertools.product(*axes)]


def split_damping(context: BoundContext, dynamics: Any, pieces: int, first: int = 1) -> list[BoundContext]:
    """The context's box cut into ``pieces`` equal sub-boxes along the one uncertain damping (``theta[first:]``) whose
    interval spreads the next configuration most (``deviation_j |v_j| (M_e^{-1})_jj`` at the box's centre, the
    acceleration it can change at the current state); ``[context]`` for ``pieces <= 1`` or no damping that deviates.
    Their union is the box, so the largest of their rows is sound for it; each sub-box's hull is narrower along that
    joint and its curvature term (module docstring, Fact 2, quadratic in the hull's width) smaller."""
    deviation = np.asarray(context.deviation, dtype=float)
    if pieces <= 1 or not bool((deviation[first:] > 0.0).any()):
        return [context]
    dofs = np.asarray(dynamics.uncertain_dofs, dtype=np.int64)
    ref, lower = np.asarray(context.theta_ref, dtype=float), np.asarray(context.theta_lower, dtype=float)
    inverse_diagonal = np.diag(np.linalg.inv(dynamics.effective_inertia(ref)))[dofs]
    spread = deviation[first:] * np.abs(dynamics.velocity[dofs]) * inverse_diagonal
    j = first + int(np.argmax(spread))
    ends = ref[j] - deviation[j] + 2.0 * deviation[j] * np.arange(pieces + 1) / pieces
    boxes = []
    for lo, hi in zip(ends[:-1], ends[1:]):
        r, d, low = ref.copy(), deviation.copy(), lower.copy()
        r[j], d[j], low[j] = 0.5 * (lo + hi), 0.5 * (hi - lo), max(float(lower[j]), float(lo))
        boxes.append(BoundContext(r, d, float(np.linalg.norm(d)), low))
    return boxes


@dataclass
class _Piece:
    """One piece of the cover: the damping box ``box`` with its first parameters (the mass, or a payload's ten)
    restricted to the piece ``[lo, hi]`` of the mass (the total mass ``s``, or the payload's mass), its vertex models'
    boxes and their steps, the hull's rows, and how often it was cut (:meth:`VertexStepRows.refine`)."""

    box: BoundContext
    lo: float
    hi: float
    kind: str  # "ratio": Fact 3's (1/s, d/s) vertices; "mass": the mass in the rows' own form; "payload": a payload piece
    contexts: list[BoundContext]  # the vertex models' boxes, one per step
    steps: list[VertexBase]  # their rows (empty where the rows are compiled: VertexStepRows._compiled)
    hull: VertexBase | None  # the base's rows for the piece's whole box (None where compiled)
    depth: int = 0
    com: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None  # a payload piece's centre-of-mass box [m]


class VertexStepRows(StepRows):
    """The rows of one step over the context's box from its damping vertices (module docstring).

    Args:
        base: The step's rows for ``context`` (their barrier state is shared; their own context is the hull's).
        context: The box: ``theta_ref -+ deviation``.
        mass_pieces: Pieces of the mass interval where the model has fixed inertia (armature, implicit known damping).
        ratio_pieces: Pieces of equal ratio of the mass interval where it has none (Fact 3).
        refine: Cut, at each input the rows are built at, the piece that gives a missed barrier its row, up to
            :data:`MAX_DEPTH` times (:meth:`refine`); ``False``: the pieces stay as built.

    :attr:`pieces` is empty where the context's box holds no consistent payload; such rows must not be used (the
    builder returns ``None`` instead).
    """

    def __init__(
        self, base: VertexBase, context: BoundContext, *, mass_pieces: int = MASS_PIECES, ratio_pieces: int = RATIO_PIECES,
        refine: bool = False,
    ) -> None:
        builder = base.builder
        dyn = builder.dynamics
        self._base, self._dyn, self._refine = base, dyn, refine
        self._payload: PayloadBoxes | None = getattr(dyn, "payload", None)
        # the compiled sums (iclsafe.dynamics._vertex_kernels) where the base is a fused step's: its prepare_rows output
        self._compiled = None if self._payload is not None or refine else getattr(base, "compiled_rows", None)
        self._first = len(context.theta_ref) - len(dyn.uncertain_dofs)  # theta[first:] are the dampings
        self.vertices = damping_vertices(context, self._first)
        self.pieces: list[_Piece] = []
        if self._payload is not None:
            lo, hi = (float(x) for x in self._payload.mass)
            ends = lo + (hi - lo) * np.arange(PAYLOAD_PIECES + 1) / PAYLOAD_PIECES if hi > lo else np.array([lo, hi])
            self.pieces = [p for a, b in zip(ends[:-1], ends[1:]) if (p := self._piece("payload", context, float(a), float(b), 0))]
        elif context.deviation[0] > 0.0 and not np.any(dyn.fixed_inertia):
            s_lo, s_hi = float(context.theta_ref[0] - context.deviation[0]), float(context.theta_ref[0] + context.deviation[0])
            n = max(1, int(ratio_pieces))
            ends = s_lo * (s_hi / s_lo) ** (np.arange(n + 1) / n)  # equal ratios
            self.pieces = [p for a, b in zip(ends[:-1], ends[1:]) if (p := self._piece("ratio", context, float(a), float(b), 0))]
        else:
            n = max(1, int(mass_pieces)) if context.deviation[0] > 0.0 else 1
            half = float(context.deviation[0]) / n
            centres = [float(context.theta_ref[0] - context.deviation[0] + (2 * p + 1) * half) for p in range(n)]
            self.pieces = [p for c in centres if (p := self._piece("mass", context, c - half, c + half, 0, (c, half)))]
        self._last: tuple | None = None  # type: ignore[type-arg]
        self._scale = (1.0 + builder._lift * dyn.dt) / dyn.dt  # psi per unit of H at the next configuration
        self.h, self.psi, self.target, self.crossing, self.y = base.h, base.psi, base.target, base.crossing, base.y
        if self._compiled is not None and self.pieces:
            contexts = [c for piece in self.pieces for c in piece.contexts]
            self._ends = np.cumsum([0] + [len(piece.contexts) for piece in self.pieces]).astype(np.int64)
            self._scales = np.array([builder.row_scale(c.theta_ref + c.deviation) for c in contexts])
            self._references = VK.vertex_references(
                self._compiled, *(np.array([getattr(c, name) for c in contexts], dtype=float) for name in ("theta_ref", "deviation", "theta_lower")),
            )

    def _piece(
        self, kind: str, box: BoundContext, lo: float, hi: float, depth: int, centre: tuple[float, float] | None = None,
        com: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
    ) -> _Piece | None:
        """The piece of ``box``'s damping box over the masses ``[lo, hi]``: Fact 3's vertices (``"ratio"``), each damping
        vertex's rows with the mass in their own form about ``centre = (s_mid, half)`` (``"mass"``, default the
        interval's), or with the ten parameters of the payloads of that mass that lie in ``box`` (``"payload"``;
        ``None`` if there are none)."""
        base, first = self._base, self._first
        ref, deviation = np.asarray(box.theta_ref, dtype=float), np.asarray(box.deviation, dtype=float)
        contexts: list[BoundContext] = []
        if kind == "ratio":
            d_lo, d_hi = ref[1:] - deviation[1:], ref[1:] + deviation[1:]
            for s in (lo, hi):
                axes = [(a * s / hi, b * s / lo) if w > 0.0 else (r * s / hi, r * s / lo) if r != 0.0 else (0.0,)
                        for a, b, r, w in zip(d_lo, d_hi, ref[1:], deviation[1:])]
                for d in itertools.product(*axes):
                    theta = np.array([s, *d])
                    contexts.append(BoundContext(theta, np.zeros_like(theta), 0.0, theta))
            return _Piece(box, lo, hi, kind, contexts, self._steps(contexts), None if self._compiled is not None else base, depth)
        if kind == "payload":
            assert self._payload is not None
            if com is None:
                com = (np.asarray(self._payload.com_lower, dtype=float), np.asarray(self._payload.com_upper, dtype=float))
            inner_lo, inner_hi = self._payload.box((lo, hi), com)
            inner_lo = np.maximum(inner_lo, ref[:first] - deviation[:first])
            inner_hi = np.minimum(inner_hi, ref[:first] + deviation[:first])
            if np.any(inner_lo > inner_hi):
                return None
            mid, half_width, floor = 0.5 * (inner_lo + inner_hi), 0.5 * (inner_hi - inner_lo), inner_lo
        else:
            s_mid, half = (0.5 * (lo + hi), 0.5 * (hi - lo)) if centre is None else centre
            mid, half_width = np.array([s_mid]), np.array([half])
            floor = np.array([max(float(box.theta_lower[0]), s_mid - half)])
        inner_only = np.r_[half_width, np.zeros(deviation.size - first)]
        for v in damping_vertices(box, first):
            contexts.append(BoundContext(np.r_[mid, v[first:]], inner_only, float(np.linalg.norm(half_width)), np.r_[floor, v[first:]]))
        if kind == "payload":
            return _Piece(box, lo, hi, kind, contexts, self._steps(contexts), base, depth, com)
        if self._compiled is not None:
            return _Piece(box, lo, hi, kind, contexts, [], None, depth)
        hull = base.with_context(BoundContext(np.r_[mid, ref[1:]], np.r_[half_width, deviation[1:]],
                                              float(np.hypot(half_width[0], np.linalg.norm(deviation[1:]))),
                                              np.r_[floor, np.asarray(box.theta_lower, dtype=float)[1:]]))
        return _Piece(box, lo, hi, kind, contexts, self._steps(contexts), hull, depth)

    def _steps(self, contexts: list[BoundContext]) -> list[VertexBase]:
        """The base's rows for each vertex model's box (none where the rows are compiled: the kernels take the boxes)."""
        return [] if self._compiled is not None else [self._base.with_context(c) for c in contexts]

    def refine(self, piece: _Piece) -> list[_Piece]:
        """``piece`` cut in up to four: its mass interval halved (in ratio for Fact 3's vertices: their damping widening
        about halved; else the mass remainder about a quarter) and the damping that spreads the step most halved
        (:func:`split_damping`: that joint's hull width halved, the curvature term about a quarter); a payload piece in
        up to eight, its centre-of-mass box also halved along its longest side (its first moment's range halved).
        Their union holds the piece, so the rows stay sound."""
        mid = math.sqrt(piece.lo * piece.hi) if piece.kind == "ratio" else 0.5 * (piece.lo + piece.hi)
        coms: list[tuple[NDArray[np.float64], NDArray[np.float64]] | None] = [piece.com]
        if piece.com is not None:  # a payload piece: its centre-of-mass box halved along its longest side too
            c_lo, c_hi = piece.com
            j = int(np.argmax(c_hi - c_lo))
            c_mid = 0.5 * (c_lo[j] + c_hi[j])
            coms = [(c_lo, np.where(np.arange(3) == j, c_mid, c_hi)), (np.where(np.arange(3) == j, c_mid, c_lo), c_hi)]
        children = [self._piece(piece.kind, box, a, b, piece.depth + 1, com=com)
                    for box in split_damping(piece.box, self._dyn, 2, self._first)
                    for a, b in ((piece.lo, mid), (mid, piece.hi)) for com in coms]
        return [c for c in children if c is not None]

    def planes(self, u: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
        """Every piece's and vertex's row at ``u`` (the curvature between the vertices included) as planes in the input:
        ``(A, value, row)``, the plane ``j`` of barrier ``row[j]`` is ``value_j + A_j^T (u' - u)``, shapes ``(P, m)``,
        ``(P,)``, ``(P,)`` with ``P = pieces x vertices x rows``. Their largest per barrier is :meth:`at`'s row; a QP on all
        of them at once sees every vertex (the largest alone shows only one tangent per build)."""
        if self._compiled is not None:
            value, a, c_u, _, _ = self._compiled_groups(u)
            G, n, m = a.shape
            return (a + c_u).reshape(G * n, m), value.reshape(G * n), np.tile(np.arange(n), G)
        groups = [g for found in self._groups(u) for g in found]
        A = np.concatenate([g[1] + g[2] for g in groups])
        value = np.concatenate([g[0] for g in groups])
        row = np.tile(np.arange(groups[0][0].size), len(groups))
        return A, value, row

    def at(self, u: NDArray[np.float64]) -> ConstraintRows:
        u = np.ascontiguousarray(u, dtype=float)
        if self._compiled is not None:
            values, a_all, c_u_all, remainders, psi_nexts = self._compiled_groups(u)
            largest, rows = np.argmax(values, axis=0), np.arange(values.shape[1])  # the first largest, as below
            value, a, c_u = values[largest, rows], a_all[largest, rows], c_u_all[largest, rows]
            return ConstraintRows(
                a=a, phi=np.zeros((a.shape[0], self.vertices[0].size)), c=value - a @ u, h=self.h, psi=self.psi, y=self.y,
                target=self.target, remainder=remainders[largest, rows], psi_next=psi_nexts[largest, rows], phi_u=None, c_u=c_u,
                u_lin=u,
            )
        groups = [g for found in self._groups(u) for g in found]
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

    def _compiled_groups(self, u: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """:meth:`_groups` by the compiled sums (:func:`~iclsafe.dynamics._vertex_kernels.vertex_groups`), every piece's
        vertices stacked in order: ``(value, a, c_u, remainder + s rho, psi_next)``, shapes ``(G, n)``, ``(G, n, m)``,
        ``(G, n, m)``, ``(G, n)``, ``(G, n)``; cached for the last ``u``."""
        u = np.ascontiguousarray(u, dtype=float)
        if self._last is not None and np.array_equal(self._last[0], u):
            return self._last[1]  # type: ignore[no-any-return]
        found = VK.vertex_groups(u, self._compiled, self._references, self._ends, self._scales, self._scale)
        raise_pending()
        self._last = (u.copy(), found)
        return found  # type: ignore[no-any-return]

    def _groups(self, u: NDArray[np.float64]) -> list[list[tuple]]:  # type: ignore[type-arg]
        """Per piece, ``(W_pv, a_v, c_u, remainder + s_hi rho, psi_next)`` per row for each of its vertices ``v`` at ``u``
        (module docstring), cached for the last ``u``. With ``refine``, while a barrier's row is above zero and the
        piece that gives it is cut fewer than :data:`MAX_DEPTH` times, that piece is replaced by its four
        (:meth:`refine`) and the rows recomputed there (up to :data:`MAX_PIECES` pieces)."""
        u = np.ascontiguousarray(u, dtype=float)
        if self._last is not None and np.array_equal(self._last[0], u):
            return self._last[1]
        found = [self._evaluate(piece, u) for piece in self.pieces]
        while self._refine:
            largest = np.array([np.max([g[0] for g in groups], axis=0) for groups in found])  # (pieces, rows)
            worst = np.argmax(largest, axis=0)
            missed = np.flatnonzero(largest.max(axis=0) > 0.0)
            cut = sorted({int(worst[i]) for i in missed if self.pieces[int(worst[i])].depth < MAX_DEPTH})
            cuts = [(index, self.refine(self.pieces[index])) for index in cut]
            if not cuts or len(self.pieces) + sum(len(children) - 1 for _, children in cuts) > MAX_PIECES:
                break
            for index, children in reversed(cuts):
                self.pieces[index:index + 1] = children
                found[index:index + 1] = [self._evaluate(child, u) for child in children]
        self._last = (u.copy(), found)
        return found

    def _evaluate(self, piece: _Piece, u: NDArray[np.float64]) -> list[tuple]:  # type: ignore[type-arg]
        """One piece's vertex rows at ``u`` with the curvature between its vertices added (module docstring): each row's
        ``phi`` term at the end of its step's box where it is largest, ``rho`` times the rows' scale there."""
        lo = hi = None
        found = []
        row_scale = self._base.builder.row_scale
        for step in piece.steps:
            r, q1, delta = step.at_with_reach(u)
            ref, dev = step.context.theta_ref, step.context.deviation
            theta = np.where(r.phi > 0.0, ref + dev, ref - dev)  # each row's worst end of its step's box
            value = r.a @ u + np.einsum("ij,ij->i", r.phi, theta) + r.c
            c_u = np.zeros_like(r.a) if r.c_u is None else np.array(r.c_u, dtype=float)
            if r.phi_u is not None:
                c_u += np.einsum("ijm,ij->im", r.phi_u, theta)
            found.append((value, r.a, c_u, np.asarray(r.remainder, dtype=float), r.psi_next, row_scale(ref + dev)))
            lo = q1 - delta if lo is None else np.minimum(lo, q1 - delta)
            hi = q1 + delta if hi is None else np.maximum(hi, q1 + delta)
        assert lo is not None and hi is not None
        assert piece.hull is not None
        _, _, curvature = piece.hull.barriers_at(0.5 * (lo + hi), 0.5 * (hi - lo), local=True)
        rho = 2.0 * self._scale * curvature  # the barrier's curvature about the hull's centre, in psi
        return [(value + scale * rho, a, c_u, remainder + scale * rho, psi_next) for value, a, c_u, remainder, psi_next, scale in found]
