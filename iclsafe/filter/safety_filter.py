r"""The safety filter: the QP of eq. 20 with one row per barrier, checked against the plant's own step.

.. math::
    u^* = \arg\min_u \|u - u_{nom}\|_W^2 \quad\text{s.t.}\quad
    a_i^T u \le -\theta_{con,i} - c_i\ \ \forall i, \qquad u \in U,

where ``theta_con_i`` bounds :math:`\phi_i^T\theta` per the filter's :class:`Mode`, ``U`` is
the actuator box and :math:`\|x\|_W^2 = \sum_j w_j x_j^2` with the filter's ``input_weight``
(default all ones: the least change in the input's own units). A diagonal ``W`` keeps the box
projection a clip, so step 1 below is the QP's solution in any such metric. On an arm whose
joints differ widely in inertia, ``w_j = (B^T M^{-1} B)_{jj}`` (:func:`~iclsafe.mjcf.inertia_weight`)
weights each actuator by the acceleration a unit of it gives its own joint: the diagonal of the
kinetic metric :math:`\Delta\ddot q^T M \Delta\ddot q = \Delta u^T B^T M^{-1} B \Delta u` of the
change the filter makes (with ones, the cheapest torque for a target is on the lightest joint,
which then spins up).

**Linearise, solve, check.** With a :class:`~iclsafe.dynamics.RowBuilder` the rows of a step
are exact at the input they are built for and a first-order model elsewhere
(:class:`~iclsafe.dynamics.ConstraintRows`). Each step the filter

1. builds the rows at the box-clipped nominal input ``u_0``; if every row holds there, ``u_0``
   is applied (no solver call: it is then the QP's solution exactly);
2. otherwise solves the QP on those rows, builds the rows again at the answer ``u_1`` and
   checks them there exactly; a row that misses (the barrier's curvature in ``u`` between
   ``u_0`` and ``u_1``) is tightened for the next solve by how much its model under-predicted
   the miss, and the QP is solved on the rows at ``u_1``, and so on, up to ``linearisations``
   builds in all;
3. applies the first input that every row, built at that input, accepts;
4. if none does, searches near the best answer ``u_b`` (the smallest largest scaled miss ``e``):
   the input deepest inside every tangent model built this step, within ``|u - u_b|_inf <= 8 e``
   (a linear program), and the points of the segment from it back towards ``u_b``
   at ``s = 1, 1/2, 1/4``, each checked by the rows built there; the last accepted one nearest
   ``u_b`` is applied (status ``"restored"``). If none is accepted, cutting planes on the whole
   actuator box: the input nearest the target at least ``e`` inside every model built so far
   (a linear program), checked by the rows built there, whose model joins the others when it
   misses (up to :data:`CUTTING_PLANES` programs; the depth is quartered after a program without
   an answer). The rows' parameter bounds (support functions of ``phi(u)``) and remainders
   are convex in ``u``, so tangent models tend to put each QP answer just outside them, and near a kink of those bounds
   the backoff of step 2 may not catch up within ``linearisations`` builds; an input inside
   the models holds where such an answer misses. Where the rows move far with ``u`` (the
   7-joint arm with an unknown payload, robust over the whole box: the models of two builds
   send each answer to the other's side) only the models of all builds together find one.
   If the search finds none,
5. where the builder has rows over the box that are tighter than the mode's where those are loose
   (:meth:`~iclsafe.dynamics.RowBuilder.box_rows`: the rows at the vertices of the damping box, over
   pieces of the mass or of a payload's consistent set, :mod:`~iclsafe.dynamics.vertex_rows`), steps
   2-4 run again in Python with each barrier's row the smaller of the two at every input
   (:mod:`~iclsafe.filter.least_rows`); an answer of that pass is applied only if the rows built
   at it accept it. If it finds none, the
   same again with the box rows at their next refinement level (finer pieces of the box, each
   costlier), until a level finds an input or there is no finer level. Steps the mode's rows
   solve never get here, so they are bitwise as without it. If this finds none either, the step
   is infeasible: the input with the smallest largest (scaled) miss of the mode's rows is
   applied, and the step reports how far it misses each row.

Every applied input is thus checked by the rows built at it, which for known parameters are
the plant's discrete step itself: no trust region, no curvature bound in ``u``. Rows given
directly (:class:`~iclsafe.dynamics.ConstraintRows`, not through a builder) are solved once on
the actuator box.

**Compiled step.** With the compiled solver (:class:`~iclsafe.filter.ProjectionQP`, the default)
and rows that come as arrays (:attr:`~iclsafe.dynamics.StepRows.has_arrays`: the fused
Euler-Lagrange builder), each pass of step 2 (bound, scaled QP, exact check, backoff, tightened
solve, next input) is one kernel (:mod:`iclsafe.filter._step_kernel`); when the builder's whole
step is compiled (:meth:`~iclsafe.dynamics.RowBuilder.step_arguments`: affine coordinates and
built-in barriers only) the context, the rows and steps 1-3 are one call, else a short Python loop
calls the rows (MuJoCo's kinematics for chains, callbacks for barriers of your own) and the pass in
turn. Same functions in
the same order: bitwise the answers of the Python loop, which does any step that leaves the usual
path there (a non-finite or unreachable row, a QP without a solution, and with ``restore`` a step
that ends unverified, for step 4) from its start.

**Scaling.** Each row is divided by ``||a_i||`` before the solver sees it (see
:class:`SafetyProblem`), so badly scaled models (``||a|| ~ 1e5`` or ``1e-5``) reach the solver as
rows of unit gradient.

**No solution**: the filter never applies ``u_nom`` silently and never
crashes mid-run. It solves the relaxed QP

.. math::
    \min_{u,\sigma\ge0} \tfrac12\|u - u_{nom}\|_W^2 + \rho\,(\tfrac12\|\sigma\|^2 + 1^T\sigma)
    \quad\text{s.t.}\quad \hat a_i^T u - \sigma_i \le \hat b_i,\ u \in U_r,

(scaled rows; ``rho`` = ``slack_penalty`` times the largest ``w_j``, so the slacks outweigh every input alike) and
applies its input (after it has been checked as in 3). ``U_r`` is the actuator
box, and for an input without actuator limits additionally ``|u_j - u_{nom,j}| <= relax_radius
(1 + ||u_nom||_inf)``: rows that cannot all hold never send an unlimited input off to infinity.
If the solver fails on that too, the **fallback** is the input of ``U_r`` that minimises the
largest scaled violation ``max_i (a_i^T u - b_i)/||a_i||`` (:func:`least_violation_input`, a linear
program).
With ``on_infeasible="raise"`` it raises :class:`~iclsafe.exceptions.NoSolutionFound` instead.

**Faults.** A non-finite estimate or certificate makes the filter use the robust bound for
the step; non-finite rows are left out and the input is the least-violation input of the
finite ones (or, if none is finite, the previous input); the step's ``fault`` says which.
"""

from __future__ import annotations

import itertools
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..barriers import python_calls
from ..rows import BoundContext, ConstraintRows, RowArrays, RowBuilder, StepRows, rows_from_arrays
from ..estimator.transported import TransportedSet, decayed, narrowed_deviation, transported_bound
from ..exceptions import ConfigurationError, NoSolutionFound
from ..parameters import ParameterSet
from .backends import DEFAULT_SOLVER, ProjectionQP, QPBackend, make_backend
from .guarded_rows import GuardedStepRows
from .least_rows import LeastStepRows
from .problem import FilterResult, SafetyProblem
from .tuning import FilterTuning
from . import _kernels as _K
from . import _step_kernel as _S
from .uncertainty import Mode, icl_bound, oracle_bound, parameter_context, robust_bound

ICL_BOUNDS = ("transported", "paper")
_FEASIBLE = _K.FEASIBLE  # scaled violation a "solved" answer may have
_NO_MODEL = _S.PassModel(np.zeros((0, 0)), np.zeros(0), np.zeros(0), np.zeros(0))  # the "last pass" of a step's first pass
_Accepted = tuple[float, NDArray[np.float64], SafetyProblem, NDArray[np.float64]]
"""An input every row accepts: ``(largest scaled row, u, problem, excess)`` of the rows built there."""
CUTTING_PLANES = 8
"""Step 4's second search: at most this many linear programs, each for the input nearest the target inside every row
model built so far (``e`` deep, quartered after a program without an answer)."""


class _Effort(NamedTuple):
    """What a step took: its rows were built ``built`` times and its QP solved ``solves`` times, in ``seconds`` of wall
    time, ``rows_seconds`` of them building rows (:attr:`FilterResult.linearisations`, ``solves``, ``solve_time``,
    ``rows_time``)."""

    built: int
    solves: int
    seconds: float
    rows_seconds: float


class SafetyFilter:
    """Minimally modifies a nominal input so that every barrier row holds.

    Args:
        parameter_set: ``Theta``; its support function is the robust bound.
        u_lower, u_upper: Actuator limits, shape ``(m,)`` (``+-inf`` where unlimited).
        mode: ``"icl"`` (eq. 17), ``"robust"`` (eq. 13) or ``"oracle"``.
        theta_true: Required for ``oracle`` only (a reference, never deployable).
        solver: A :class:`~iclsafe.filter.QPBackend` instance, or a name: ``"projection"`` (the default: the
            compiled exact solver, :class:`~iclsafe.filter.ProjectionQP`), ``"piqp"`` (persistent PIQP solver updated
            in place), a name given to :func:`~iclsafe.filter.register_backend`, or any qpsolvers solver
            (:func:`~iclsafe.filter.available_backends` lists them).
        input_weight: ``w_j``, shape ``(m,)``, finite and ``> 0``: the QP's cost is ``1/2 sum_j w_j (u_j - u_nom_j)^2``
            (module doc; :func:`~iclsafe.mjcf.inertia_weight` for an arm). ``None`` (default): all ones. Read-only
            once the filter is made.
        icl_bound: How ``icl`` bounds a row's uncertain term: ``"transported"`` (default; the
            transported-set bound of :mod:`iclsafe.estimator.transported`, never looser than
            eq. 17, when the estimator provides one) or ``"paper"`` (eq. 17 exactly).
        guard_changes: Also keep every barrier for one step if the truth changes to anything in ``Theta``
            unannounced (a payload grasped): each row is the larger of the mode's row and a row that keeps
            ``H(q') <= 0`` for every ``theta`` of ``Theta`` (:mod:`~iclsafe.filter.guarded_rows`; rows built twice
            per input, in Python). Robust rows need no guard; ``False``: the paper's filter.
        tuning: How a step is solved (:class:`~iclsafe.filter.FilterTuning`: ``on_infeasible``, ``slack_penalty``
            (``rho`` of the module doc), ``active_tolerance``, ``linearisations`` (module doc), ``relax_radius``
            (every path of an infeasible step -- the relaxed QP, the fallback, step 4's searches, step 5 -- ends
            inside it), ``restore`` (step 4), ``compiled``); each is also an attribute of the filter.
    """

    def __init__(
        self,
        parameter_set: ParameterSet,
        u_lower: ArrayLike,
        u_upper: ArrayLike,
        *,
        mode: str | Mode = Mode.ICL,
        theta_true: ArrayLike | None = None,
        solver: str | QPBackend = DEFAULT_SOLVER,
        icl_bound: str = "transported",
        guard_changes: bool = False,
        input_weight: ArrayLike | None = None,
        tuning: FilterTuning = FilterTuning(),
    ) -> None:
        self.mode = Mode.parse(mode)
        self.parameter_set = parameter_set
        self.u_lower, self.u_upper = _input_limits(u_lower, u_upper)
        self.theta_true: NDArray[np.float64] | None = _oracle_truth(self.mode, theta_true, parameter_set.dim)
        if icl_bound not in ICL_BOUNDS:
            raise ConfigurationError(f"icl_bound must be one of {list(ICL_BOUNDS)}, got {icl_bound!r}")
        if not isinstance(tuning, FilterTuning):
            raise ConfigurationError(f"tuning must be a FilterTuning, got {type(tuning).__name__}")
        self.icl_bound = icl_bound
        self.on_infeasible = tuning.on_infeasible
        self.slack_penalty = float(tuning.slack_penalty)
        self.active_tolerance = float(tuning.active_tolerance)
        self.linearisations = int(tuning.linearisations)
        self.relax_radius = float(tuning.relax_radius)
        self.restore = bool(tuning.restore)
        self.guard_changes = bool(guard_changes)
        self._robust_context = BoundContext(*parameter_context(Mode.ROBUST, parameter_set, parameter_set.center, 0.0, None))
        self._unverified = False
        self._backend: QPBackend = make_backend(solver)
        self.solver = self._backend.name
        self._relaxed_backend: QPBackend | None = None
        m = self.u_lower.size
        self.input_weight = _input_weight(input_weight, m)
        self._P = np.diag(self.input_weight)
        self._metric_scale = np.sqrt(self.input_weight)  # (the 1-norm of the linear programs, in the QP's metric)
        self._theta_shape = (parameter_set.dim,)
        self._bounded = np.isfinite(self.u_lower) & np.isfinite(self.u_upper)
        self._range: float | None = float(np.max(self.u_upper - self.u_lower)) if self._bounded.all() else None
        self._backend.setup(self._P)
        self.use_compiled(tuning.compiled)
        self.reset()

    def use_compiled(self, compiled: bool) -> None:
        """The per-step bookkeeping through the compiled kernels (``Theta`` a ``Box`` or a ``Ball``; anything else, or
        ``compiled=False``, the NumPy reference path)."""
        from ..parameters import Ball, Box

        theta = self.parameter_set
        self._kernel: tuple[int, NDArray[np.float64], NDArray[np.float64]] | None = None
        if compiled and type(theta) in (Box, Ball):  # (a subclass may override the set's maths in Python)
            p1, p2 = theta.kernel_params  # type: ignore[attr-defined]
            self._kernel = (theta.kind, p1.copy(), p2.copy())  # type: ignore[attr-defined]
        self._box = theta.bounding_box()
        self._diameter = float(theta.diameter)
        self._mode_code = {Mode.ROBUST: _K.ROBUST, Mode.ICL: _K.ICL, Mode.ORACLE: _K.ORACLE}[self.mode]
        self._no_truth = np.zeros(theta.dim)
        self._no_transport = (np.eye(theta.dim), np.ones(theta.dim), np.eye(theta.dim), np.zeros(theta.dim), 0.0)

    def spawn_backend(self) -> QPBackend:
        """A new back-end of this filter's solver (for another filter beside this one)."""
        return self._backend.spawn()

    @property
    def tuning(self) -> FilterTuning:
        """The filter's solving knobs as they are now (its attributes, which a caller may have changed since it was
        made), as a :class:`~iclsafe.filter.FilterTuning`: what a copy of this filter is made with."""
        return FilterTuning(
            on_infeasible=self.on_infeasible, slack_penalty=self.slack_penalty, active_tolerance=self.active_tolerance,
            linearisations=self.linearisations, relax_radius=self.relax_radius, restore=self.restore, compiled=self.compiled,
        )

    @property
    def compiled(self) -> bool:
        """The per-step bookkeeping goes through the compiled kernels (``Theta`` a ``Box`` or a ``Ball``)."""
        return self._kernel is not None

    def _kernel_inputs(
        self, theta_hat: NDArray[np.float64], theta_ub: float, transported: TransportedSet | None
    ) -> tuple[int, bool, tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], float]]:
        """``(mode code, use transport, transport arrays)`` for the kernels (robust on an unusable estimate)."""
        mode = self._mode_code
        if mode == _K.ICL and self.estimate_fault(theta_hat, theta_ub) is not None:
            return _K.ROBUST, False, self._no_transport
        if mode == _K.ICL and transported is not None and self.icl_bound == "transported":
            t = transported
            return mode, True, (t.basis, decayed(t.decay, t.steps), t.anchor, t.theta_hat_0, float(t.allowance))
        return mode, False, self._no_transport

    def _bound_args(self, theta_hat: NDArray[np.float64], theta_ub: float, transported: TransportedSet | None) -> _K.BoundInputs:
        """What the bound kernels read besides the rows, for one step (:class:`~iclsafe.filter._kernels.BoundInputs`)."""
        assert self._kernel is not None
        mode, use, (basis, decay_n, anchor, theta0, allowance) = self._kernel_inputs(theta_hat, theta_ub, transported)
        kind, p1, p2 = self._kernel
        truth = self.theta_true if self.theta_true is not None else self._no_truth
        hat = np.asarray(theta_hat, dtype=float) if mode == _K.ICL else self._no_truth
        return _K.BoundInputs(mode, kind, p1, p2, hat, float(theta_ub) if mode == _K.ICL else 0.0, use, basis, decay_n, anchor, theta0,
                              allowance, truth)

    @property
    def needs_transport(self) -> bool:
        """The filter uses the estimator's transported set (``icl`` with ``icl_bound="transported"``)."""
        return self.mode is Mode.ICL and self.icl_bound == "transported"

    def reset(self) -> None:
        """Forget the previous input (the fallback of a step with no finite row); call before a new run."""
        self._u_prev: NDArray[np.float64] | None = None
        self._zero_arrays: dict[tuple[int, ...], NDArray[np.float64]] = {}

    # ----------------------------------------------------------------- bounds
    def estimate_fault(self, theta_hat: NDArray[np.float64], theta_ub: float) -> str | None:
        """Why ``(theta_hat, theta_UB)`` cannot be used this step (non-finite, wrong shape, negative certificate), or ``None``.

        Only ``icl`` uses them; on a fault it falls back to the robust bound for the step.
        """
        if self.mode is not Mode.ICL:
            return None
        if type(theta_hat) is np.ndarray and theta_hat.shape == self._theta_shape and math.isfinite(float(theta_hat @ theta_hat)):
            # (a finite sum of squares means every entry is finite: the per-step fast path)
            if isinstance(theta_ub, float) and math.isfinite(theta_ub) and theta_ub >= 0.0:
                return None
        theta_hat = np.asarray(theta_hat, dtype=float)
        if theta_hat.shape != (self.parameter_set.dim,) or not np.all(np.isfinite(theta_hat)):
            return f"non-finite or mis-shaped estimate theta_hat={np.asarray(theta_hat).tolist()}: robust bound used"
        if not (np.isfinite(theta_ub) and theta_ub >= 0.0):
            return f"invalid certificate theta_UB={theta_ub!r} (need finite and >= 0): robust bound used"
        return None

    def bound(
        self,
        phi: NDArray[np.float64],
        theta_hat: NDArray[np.float64],
        theta_ub: float,
        transported: TransportedSet | None = None,
    ) -> NDArray[np.float64]:
        """``theta_con`` for each row, per the filter's mode (and ``icl_bound``); shape ``(d,)``.

        With an unusable estimate or certificate (:meth:`estimate_fault`) ``icl`` gives the robust bound.
        """
        if self._kernel is not None:
            return _K.bound(self._bound_args(theta_hat, theta_ub, transported), np.ascontiguousarray(phi, dtype=float))
        return self.bound_reference(phi, theta_hat, theta_ub, transported)

    def bound_reference(
        self,
        phi: NDArray[np.float64],
        theta_hat: NDArray[np.float64],
        theta_ub: float,
        transported: TransportedSet | None = None,
    ) -> NDArray[np.float64]:
        """:meth:`bound` in plain NumPy (the reference the compiled path is tested against)."""
        if self.mode is Mode.ORACLE:
            return oracle_bound(phi, self.theta_true)  # type: ignore[arg-type]
        if self.mode is Mode.ICL and self.estimate_fault(theta_hat, theta_ub) is None:
            if transported is not None and self.icl_bound == "transported":
                return transported_bound(phi, self.parameter_set, theta_hat, theta_ub, transported)
            return icl_bound(phi, self.parameter_set, theta_hat, theta_ub)
        return robust_bound(phi, self.parameter_set)

    def context(
        self,
        theta_hat: NDArray[np.float64],
        theta_ub: float,
        transported: TransportedSet | None = None,
    ) -> BoundContext:
        """What the rows may assume this step: the parameters the mode allows."""
        if self._kernel is not None:
            return self._context(self._bound_args(theta_hat, theta_ub, transported))
        return self.context_reference(theta_hat, theta_ub, transported)

    def _context(self, args: _K.BoundInputs) -> BoundContext:
        """:meth:`context` from the step's :meth:`_bound_args`."""
        ref, deviation, norm, lower = _K.context(args, self._box[0], self._box[1], self._diameter)
        return BoundContext(ref, deviation, float(norm), lower)

    def context_reference(
        self,
        theta_hat: NDArray[np.float64],
        theta_ub: float,
        transported: TransportedSet | None = None,
    ) -> BoundContext:
        """:meth:`context` in plain NumPy (the reference the compiled path is tested against)."""
        mode = self.mode
        if self.estimate_fault(theta_hat, theta_ub) is not None:
            mode, transported = Mode.ROBUST, None
        ref, deviation, deviation_norm, lower = parameter_context(mode, self.parameter_set, theta_hat, theta_ub, self.theta_true)
        if mode is Mode.ICL and transported is not None and self.icl_bound == "transported":
            # |theta_j - ref_j| <= |theta_j - theta_hat_j| + |theta_hat_j - ref_j|, the first from the transported set
            box_lower, _ = self.parameter_set.bounding_box()
            spread = transported.deviation(self.parameter_set)
            deviation, lower = narrowed_deviation(deviation.copy(), lower.copy(), spread, np.asarray(theta_hat, dtype=float), ref, box_lower)
        return BoundContext(ref, deviation, deviation_norm, lower)

    # ----------------------------------------------------------------- build
    def build(
        self,
        rows: ConstraintRows,
        u_nom: NDArray[np.float64],
        theta_hat: NDArray[np.float64],
        theta_ub: float,
        *,
        u_lower: NDArray[np.float64] | None = None,
        u_upper: NDArray[np.float64] | None = None,
        transported: TransportedSet | None = None,
        names: tuple[str, ...] = (),
        backoff: NDArray[np.float64] | None = None,
    ) -> SafetyProblem:
        """The scaled QP of eq. 20 for these rows and this nominal input (inputs in ``[u_lower, u_upper]``, default the actuator box).

        ``names``: the rows' barrier names, for messages. ``backoff``: how much more each scaled row
        asks than the rows say (``>= 0``, shape ``(d,)``; :attr:`SafetyProblem.excess` ignores it).

        Raises:
            ConfigurationError: The rows' shapes do not fit the filter (``a`` ``(d, m)``, ``phi`` ``(d, p)``, ``c`` ``(d,)``).
        """
        m, p = self.u_lower.size, self.parameter_set.dim
        d = np.shape(rows.c)[0] if np.ndim(rows.c) == 1 else -1
        if np.shape(rows.a) != (d, m) or np.shape(rows.phi) != (d, p):
            raise ConfigurationError(
                f"rows must have a of shape (d, {m}), phi of shape (d, {p}) and c of shape (d,), got "
                f"{np.shape(rows.a)}, {np.shape(rows.phi)} and {np.shape(rows.c)}"
            )
        lb = self.u_lower if u_lower is None else u_lower
        ub = self.u_upper if u_upper is None else u_upper
        u_nom = np.asarray(u_nom, dtype=float)
        theta_con = self.bound(rows.phi, theta_hat, theta_ub, transported)
        a, c = np.asarray(rows.a, dtype=float), np.asarray(rows.c, dtype=float)
        model = None
        if rows.u_lin is not None and (rows.phi_u is not None or rows.c_u is not None) and np.all(np.isfinite(theta_con)):
            # the rows' first-order model in u: a + d theta_con / du + dc/du
            slope = np.zeros_like(a) if rows.phi_u is None else self.bound_slope(rows.phi, rows.phi_u, theta_con, theta_hat, theta_ub, transported)
            if rows.c_u is not None:
                slope = slope + rows.c_u
            a, c = a + slope, c - slope @ rows.u_lin
            model = (a, c)
        if self._kernel is None and not np.all(np.isfinite(theta_con)):
            theta_con = np.where(np.isfinite(theta_con), theta_con, robust_bound(rows.phi, self.parameter_set))
        G, b, scale, unreachable, _, nominal_ok, _ = _K.assemble(np.ascontiguousarray(a, dtype=float), c, theta_con, u_nom, lb, ub)
        if backoff is not None:
            b = b - np.where(unreachable, 0.0, backoff)
            nominal_ok = None
        return SafetyProblem(
            P=self._P, q=self._linear_cost(u_nom), G=G, b=b, lb=lb, ub=ub, u_nom=u_nom, theta_con=theta_con, scale=scale,
            unreachable=unreachable, rows=rows, names=tuple(names),
            nominal_ok=None if nominal_ok is None else bool(nominal_ok) and bool(np.isfinite(u_nom).all()),
            a=None if model is None else model[0], c=None if model is None else model[1],
        )

    def bound_slope(
        self,
        phi: NDArray[np.float64],
        phi_u: NDArray[np.float64],
        theta_con: NDArray[np.float64],
        theta_hat: NDArray[np.float64],
        theta_ub: float,
        transported: TransportedSet | None = None,
    ) -> NDArray[np.float64]:
        """``d theta_con_i(phi_i(u)) / du`` per row, shape ``(d, m)``, from ``phi_u = d phi / du`` ``(d, p, m)``.

        By one-sided differences of :meth:`bound` along each ``phi_u[i, :, j]`` (the bound is piecewise
        linear or smooth in ``phi``, so the difference is its slope unless a kink lies within the step);
        a model for the solver only: every answer is checked by rows built at it.
        """
        if self._kernel is not None:
            return _K.bound_slope(self._bound_args(theta_hat, theta_ub, transported), np.ascontiguousarray(phi, dtype=float),
                                  np.ascontiguousarray(phi_u, dtype=float), np.asarray(theta_con, dtype=float))
        d, p, m = phi_u.shape
        directions = np.transpose(phi_u, (0, 2, 1))  # (d, m, p)
        sizes = np.sqrt((directions * directions).sum(axis=2))
        moving = sizes > 0.0
        if not moving.any():
            return np.zeros((d, m))
        norms = np.sqrt((phi * phi).sum(axis=1))
        step = 1e-7 * np.where(moving, (norms[:, None] + 1e-300) / np.where(moving, sizes, 1.0), 0.0)
        probes = (phi[:, None, :] + step[:, :, None] * directions).reshape(d * m, p)
        moved = self.bound(probes, theta_hat, theta_ub, transported).reshape(d, m)
        with np.errstate(invalid="ignore", divide="ignore"):
            slope = np.where(moving, (moved - theta_con[:, None]) / np.where(moving, step, 1.0), 0.0)
        return np.where(np.isfinite(slope), slope, 0.0)

    # ----------------------------------------------------------------- solve
    def solve(self, problem: SafetyProblem) -> FilterResult:
        """Solve ``problem`` on its box; fall back to the relaxed QP, then to the least-violation input (or raise).

        The input box's projection of ``u_nom`` minimises ``||u - u_nom||_W^2`` over the box (a clip, ``W`` being
        diagonal); when it
        also satisfies every row it is the QP's solution, and no solver is called.
        """
        start = time.perf_counter()
        x, status, infeasible, fault = self._solve(problem)
        u, active = _K.applied(x, problem.lb, problem.ub, problem.u_nom if fault is None else x, self.u_lower, self.u_upper, self.active_tolerance)
        slack = np.nan_to_num(problem.row_violation(u), nan=np.inf) if infeasible else np.zeros(problem.b.size)
        return FilterResult(
            u=u, theta_con=problem.theta_con, active=active, infeasible=infeasible, slack=slack,
            status=status, solve_time=time.perf_counter() - start, rows=problem.rows, fault=fault, linearisations=0, solves=int(status != "nominal"),
        )

    def _solve(self, problem: SafetyProblem) -> tuple[NDArray[np.float64], str, bool, str | None]:
        """``(x, status, infeasible, fault)`` for ``problem`` (see :meth:`solve`)."""
        G, b, lb, ub = problem.G, problem.b, problem.lb, problem.ub
        u_nom, q, fault = problem.u_nom, problem.q, None
        if not math.isfinite(float(u_nom @ u_nom)) and not np.all(np.isfinite(u_nom)):
            # A non-finite nominal input is a fault: aim for the previous input (or the box centre) instead.
            fault = f"non-finite nominal input {u_nom.tolist()}: the previous input is the target"
            u_nom = self._hold(np.where(np.isfinite(lb) & np.isfinite(ub), 0.5 * (lb + ub), np.clip(0.0, lb, ub)), lb, ub)
            q = self._linear_cost(u_nom)
        rows_ok = math.isfinite(float(np.vdot(G, G)) + float(b @ b)) or bool(np.isfinite(G).all() and np.isfinite(b).all())
        if not rows_ok:
            bad = np.flatnonzero(~(np.isfinite(G).all(axis=1) & np.isfinite(b))).tolist()
            labels = [problem.names[i] for i in bad] if len(problem.names) == b.size else bad
            fault = f"non-finite rows {labels}: least-violation input of the finite ones"
        candidate = np.minimum(np.maximum(u_nom, lb), ub)
        nominal_ok = problem.nominal_ok if problem.nominal_ok is not None and fault is None else None
        if nominal_ok is None:
            nominal_ok = rows_ok and not problem.unreachable.any() and bool((G @ candidate <= b).all())
        x: NDArray[np.float64] | None
        if nominal_ok:
            x, status = candidate, "nominal"
        elif rows_ok:
            x, status = self._solve_rows(problem, q)
        else:
            x, status = None, "fault"
        infeasible = x is None or status == "relaxed" or not rows_ok
        if x is None:
            x, status = self._without_solution(problem, status, rows_ok, u_nom)
        return x, status, infeasible, fault

    def _solve_tightened(self, problem: SafetyProblem, backoff: NDArray[np.float64]) -> tuple[NDArray[np.float64], str, bool]:
        """``(x, status, infeasible)`` of :meth:`_solve` on ``problem.tightened(backoff)``: the tightened rows and their
        skip test in one compiled call, the solver, its answer checked in another; anything unusual (a non-finite row
        or nominal input, an unreachable row, a failed or inaccurate solve) takes the general path."""
        b, usual, nominal_ok = _K.tightened(problem.G, problem.b, problem.unreachable, backoff, problem.u_nom, problem.lb, problem.ub)
        if usual and nominal_ok:
            return np.minimum(np.maximum(problem.u_nom, problem.lb), problem.ub), "nominal", False
        if usual:
            x, status = self._backend.solve(problem.q, problem.G, b, problem.lb, problem.ub)
            if x is not None and _K.answer_holds(problem.G, b, x, _FEASIBLE):
                return x, status, False
            x, status = self._without_solution(replace(problem, b=b, nominal_ok=None), status if x is None else "inaccurate", True, problem.u_nom)
            return x, status, True
        x, status, infeasible, _ = self._solve(problem.tightened(backoff))
        return x, status, infeasible

    def _solve_rows(self, problem: SafetyProblem, q: NDArray[np.float64]) -> tuple[NDArray[np.float64] | None, str]:
        """The QP of finite rows: ``(x, status)``, ``x`` ``None`` unless the solver's answer is finite and meets the rows."""
        G, b = problem.G, problem.b
        x, status = self._backend.solve(q, G, b, problem.lb, problem.ub)
        if x is not None and (not math.isfinite(float(x @ x)) or (b.size and float((G @ x - b).max()) > _FEASIBLE)):
            return None, "inaccurate"
        if x is not None and problem.unreachable.any():
            status = "relaxed"  # the reachable rows hold; the others cannot, whatever u
        return x, status

    def _without_solution(
        self, problem: SafetyProblem, status: str, rows_ok: bool, u_nom: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], str]:
        """No solution aiming at ``u_nom`` (``status`` says why): raise (``on_infeasible="raise"``), else the relaxed QP's input, or with
        non-finite rows the least-violation input of the finite ones."""
        G, b, lb, ub = problem.G, problem.b, problem.lb, problem.ub
        if rows_ok and self.on_infeasible == "raise":
            raise NoSolutionFound(
                problem,
                status,
                f"the safety QP has no solution (solver {self._backend.name}: {status}); "
                f"scaled rows G u <= b with G={G.tolist()}, b={b.tolist()} and bounds [{lb.tolist()}, {ub.tolist()}]",
            )
        if rows_ok:
            return self._solve_relaxed(problem, u_nom)
        finite = np.isfinite(G).all(axis=1) & np.isfinite(b)
        candidate = np.minimum(np.maximum(u_nom, lb), ub)
        box_lo, box_hi = self.relaxed_box(u_nom, lb, ub)
        x = (least_violation_input(G[finite], b[finite], box_lo, box_hi, candidate, self._metric_scale) if finite.any()
             else self._hold(candidate, lb, ub))
        return x, "fallback"

    def _linearised(
        self,
        rows: ConstraintRows,
        u_nom: NDArray[np.float64],
        theta_hat: NDArray[np.float64],
        theta_ub: float,
        transported: TransportedSet | None,
        names: tuple[str, ...],
        args: _K.BoundInputs | None,
    ) -> tuple[SafetyProblem, NDArray[np.float64]]:
        """The QP of rows built at an input and their exact value there (``excess``, see :meth:`SafetyProblem.excess`);
        one compiled call when the rows carry their slopes in ``u``, else :meth:`build`."""
        if args is None or rows.u_lin is None:
            problem = self.build(rows, u_nom, theta_hat, theta_ub, transported=transported, names=names)
            return problem, problem.excess(problem.u_nom if rows.u_lin is None else rows.u_lin)
        d, p = rows.phi.shape
        m = self.u_lower.size
        phi_u = rows.phi_u if rows.phi_u is not None else self._zeros((d, p, m))
        c_u = rows.c_u if rows.c_u is not None else self._zeros((d, m))
        theta_con, a, c, G, b, scale, unreachable, nominal_ok, excess = _K.linearised_problem(
            args, rows.a, rows.phi, rows.c, phi_u, c_u, rows.u_lin, u_nom, self.u_lower, self.u_upper,
        )
        if not math.isfinite(float(theta_con.sum())):  # (the kernel's bound falls back per row; a non-finite phi stays a fault)
            problem = self.build(rows, u_nom, theta_hat, theta_ub, transported=transported, names=names)
            return problem, problem.excess(rows.u_lin)
        problem = SafetyProblem(
            P=self._P, q=self._linear_cost(u_nom), G=G, b=b, lb=self.u_lower, ub=self.u_upper, u_nom=u_nom, theta_con=theta_con, scale=scale,
            unreachable=unreachable, rows=rows, names=names, nominal_ok=bool(nominal_ok), a=a, c=c,
        )
        return problem, excess

    def _linear_cost(self, target: NDArray[np.float64]) -> NDArray[np.float64]:
        """``q = -W target``: the QP's linear term for aiming at ``target`` (cost ``1/2 u^T W u + q^T u``)."""
        return -self.input_weight * target

    def _zeros(self, shape: tuple[int, ...]) -> NDArray[np.float64]:
        """A cached array of zeros (never written)."""
        out = self._zero_arrays.get(shape)
        if out is None:
            out = self._zero_arrays[shape] = np.zeros(shape)
        return out

    def _hold(self, candidate: NDArray[np.float64], lb: NDArray[np.float64], ub: NDArray[np.float64]) -> NDArray[np.float64]:
        """No finite row to go by: keep the previous input (clipped), else the clipped nominal."""
        base = candidate if self._u_prev is None else self._u_prev
        return np.minimum(np.maximum(base, lb), ub)

    def relaxed_box(self, u_nom: NDArray[np.float64], lb: NDArray[np.float64], ub: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``U_r``: the box ``[lb, ub]``, and within ``relax_radius (1 + ||u_nom||_inf)`` of ``u_nom`` in an input without limits."""
        if self._bounded.all():
            return lb, ub
        radius = self.relax_radius * (1.0 + float(np.max(np.abs(u_nom), initial=0.0)))
        free = ~self._bounded
        lo = np.where(free, np.maximum(lb, u_nom - radius), lb)
        hi = np.where(free, np.minimum(ub, u_nom + radius), ub)
        return lo, hi

    def _solve_relaxed(self, problem: SafetyProblem, target: NDArray[np.float64]) -> tuple[NDArray[np.float64], str]:
        """The relaxed QP (module doc) aiming at ``target``."""
        m, d = problem.q.size, problem.b.size
        w = self.slack_penalty * float(self.input_weight.max())
        box_lo, box_hi = self.relaxed_box(target, problem.lb, problem.ub)
        P = np.diag(np.concatenate([self.input_weight, np.full(d, w)]))
        q = np.concatenate([self._linear_cost(target), np.full(d, w)])
        G = np.hstack([problem.G, -np.eye(d)])
        lb = np.concatenate([box_lo, np.zeros(d)])
        ub = np.concatenate([box_hi, np.full(d, np.inf)])
        if self._relaxed_backend is None:
            self._relaxed_backend = self._backend.for_relaxed()
        if self._relaxed_backend.P is None or not np.array_equal(self._relaxed_backend.P, P):
            self._relaxed_backend.setup(P)  # fixed for a run: P = diag(W, w I_d)
        x, _ = self._relaxed_backend.solve(q, G, problem.b, lb, ub)
        if x is not None and np.all(np.isfinite(x)):
            return np.minimum(np.maximum(x[:m], box_lo), box_hi), "relaxed"
        # The relaxed QP is always feasible (any u in the box with enough slack): the solver failed.
        start = np.minimum(np.maximum(target, box_lo), box_hi)
        return least_violation_input(problem.G, problem.b, box_lo, box_hi, start, self._metric_scale), "fallback"

    # ------------------------------------------------------------ one step
    def __call__(
        self,
        rows: ConstraintRows | RowBuilder,
        u_nom: NDArray[np.float64],
        theta_hat: NDArray[np.float64],
        theta_ub: float,
        transported: TransportedSet | None = None,
    ) -> FilterResult:
        """The safe input for this step.

        With a :class:`~iclsafe.dynamics.RowBuilder`: linearise, solve and check (module doc).
        With :class:`~iclsafe.dynamics.ConstraintRows`: ``solve(build(rows, ...))`` on the actuator box.
        """
        u_nom = np.asarray(u_nom, dtype=float)
        if u_nom.shape != self.u_lower.shape:
            raise ConfigurationError(f"u_nom must have shape {self.u_lower.shape}, got {u_nom.shape}")
        estimate_fault = self.estimate_fault(theta_hat, theta_ub)
        if estimate_fault is not None:
            transported = None
        if isinstance(rows, ConstraintRows):
            result = self.solve(self.build(rows, u_nom, theta_hat, theta_ub, transported=transported))
        else:
            result = self._step(rows, u_nom, theta_hat, theta_ub, transported)
            self._u_prev = result.u.copy()
        return result if estimate_fault is None or result.fault else replace(result, fault=estimate_fault)

    def set_input_box(self, lower: NDArray[np.float64], upper: NDArray[np.float64]) -> None:
        """Make ``[lower, upper]`` ``(m,)`` the input box from the next step on (the arrays are copied into the filter's
        own; a box that moves with the state is set each step, see :meth:`_step`).

        Raises:
            ConfigurationError: The shapes differ from ``m``, or a lower bound is above its upper bound (or NaN).
        """
        lo, hi = _input_limits(lower, upper)
        if lo.shape != self.u_lower.shape:
            raise ConfigurationError(f"the input box must have shape {self.u_lower.shape}, got {lo.shape}")
        self.u_lower[:], self.u_upper[:] = lo, hi
        self._bounded = np.isfinite(self.u_lower) & np.isfinite(self.u_upper)
        self._range = float(np.max(self.u_upper - self.u_lower)) if self._bounded.all() else None

    def _step(
        self,
        builder: RowBuilder,
        u_nom: NDArray[np.float64],
        theta_hat: NDArray[np.float64],
        theta_ub: float,
        transported: TransportedSet | None,
    ) -> FilterResult:
        """Linearise, solve and check with the mode's rows (module doc, steps 1-4), and where they find no input, again
        with the smaller of them and the builder's box rows (step 5); the box rows' answer only where it is verified.
        Where the builder's input box moves with the state (:meth:`~iclsafe.rows.RowBuilder.input_box`), it is this
        step's box."""
        box = builder.input_box()
        if box is not None:
            self.set_input_box(*box)
        try:
            result: FilterResult | None = self._mode_step(builder, u_nom, theta_hat, theta_ub, transported)
        except NoSolutionFound as error:
            if self.mode is Mode.ORACLE:
                raise
            result, raised = None, error
        if result is not None and not (result.infeasible and result.fault is None and self.mode is not Mode.ORACLE):
            return self._within_reach(result, builder, u_nom, theta_hat, theta_ub, transported)
        boxed = self._box_step(builder, u_nom, theta_hat, theta_ub, transported)
        if boxed is None:
            if result is None:
                raise raised
            return self._within_reach(result, builder, u_nom, theta_hat, theta_ub, transported)
        return self._within_reach(boxed if result is None or not boxed.infeasible else result, builder, u_nom, theta_hat, theta_ub, transported)

    def _within_reach(
        self, result: FilterResult, builder: RowBuilder, u_nom: NDArray[np.float64], theta_hat: NDArray[np.float64], theta_ub: float,
        transported: TransportedSet | None,
    ) -> FilterResult:
        """An infeasible step's input in ``U_r`` (:meth:`relaxed_box` of the target): where a search went further out in
        an input without limits, the input clipped into ``U_r`` with the rows built there (so the step reports their
        misses at the input applied). A feasible step, or every input limited: ``result`` itself."""
        if not result.infeasible or self._bounded.all():
            return result
        target, fault = self._target(u_nom)
        lo, hi = self.relaxed_box(target, self.u_lower, self.u_upper)
        u = np.minimum(np.maximum(result.u, lo), hi)
        if np.array_equal(u, result.u):
            return result
        start = time.perf_counter()
        args, context = self._step_context(theta_hat, theta_ub, transported)
        rows = builder.prepare(context).at(u)
        problem, excess = self._linearised(rows, target, theta_hat, theta_ub, transported, builder.names, args)
        scaled = excess / problem.scale
        verified = bool(scaled.size == 0 or float(scaled.max()) <= 0.0)
        effort = _Effort(result.linearisations + 1, result.solves, result.solve_time + time.perf_counter() - start, result.rows_time)
        return self._result(u, problem.theta_con, rows, lambda: problem, excess, target, verified, result.status, result.fault or fault,
                            builder.names, effort, may_raise=False)

    def _step_context(
        self, theta_hat: NDArray[np.float64], theta_ub: float, transported: TransportedSet | None,
    ) -> tuple[_K.BoundInputs | None, BoundContext]:
        """The compiled bound's arguments (``None`` without the kernel) and the rows' context of this step, for the passes
        after the mode's (step 5, the last clip of an infeasible step's input)."""
        args = self._bound_args(theta_hat, theta_ub, transported) if self._kernel is not None else None
        return args, self._context(args) if args is not None else self.context_reference(theta_hat, theta_ub, transported)

    def _box_step(
        self,
        builder: RowBuilder,
        u_nom: NDArray[np.float64],
        theta_hat: NDArray[np.float64],
        theta_ub: float,
        transported: TransportedSet | None,
    ) -> FilterResult | None:
        """Step 5 (module doc): steps 2-4 in Python on :class:`~iclsafe.filter.least_rows.LeastStepRows` of the mode's
        rows and :meth:`~iclsafe.dynamics.RowBuilder.box_rows` over the same context; ``None`` if the builder has none."""
        start = time.perf_counter()
        args, context = self._step_context(theta_hat, theta_ub, transported)
        target, fault = self._target(u_nom)
        result: FilterResult | None = None
        for level in itertools.count():
            started = time.perf_counter_ns()
            box = builder.box_rows(context, level)
            if box is None:
                return result
            refined = self._box_level(builder, box, context, target, fault, u_nom, theta_hat, theta_ub, transported, args, start,
                                      time.perf_counter_ns() - started)
            if result is None or float(refined.slack.max(initial=0.0)) < float(result.slack.max(initial=0.0)):
                result = refined
            if not refined.infeasible:
                return refined
        return result  # (unreachable: itertools.count)

    def _box_level(
        self, builder: RowBuilder, box: StepRows, context: BoundContext, target: NDArray[np.float64], fault: str | None,
        u_nom: NDArray[np.float64], theta_hat: NDArray[np.float64], theta_ub: float, transported: TransportedSet | None,
        args: _K.BoundInputs | None, start: float, rows_ns: int,
    ) -> FilterResult:
        """Step 5 at one refinement level of the box rows ``box``: the planes' QP, then steps 2-4 on the smaller rows."""

        def bound(phi: NDArray[np.float64]) -> NDArray[np.float64]:
            return self.bound(phi, theta_hat, theta_ub, transported)

        started = time.perf_counter_ns()
        step: StepRows = LeastStepRows(builder.prepare(context), box, bound)
        if self.guard_changes and self.mode is not Mode.ROBUST:
            step = GuardedStepRows(step, builder.prepare(self._robust_context), self.parameter_set, bound)
        rows_ns += time.perf_counter_ns() - started
        planes = getattr(box, "planes", None)
        if planes is not None:
            # from the target, then from the previous input: the planes' remainders grow with the motion an input asks
            # for and their slope in u is not in the model, so planes built far out may see no input that is there
            starts = [target] if self._u_prev is None else [target, self._u_prev]
            for first in starts:
                result = self._planes_loop(step, planes, builder.names, target, first, theta_hat, theta_ub, transported, args, fault, start,
                                           rows_ns)
                if not result.infeasible:
                    return result
        backoff = self._backoff(u_nom, builder.n_rows)
        return self._python_loop(step, builder.names, target, backoff, theta_hat, theta_ub, transported, args, fault, start, rows_ns)

    def _planes_backend(self) -> QPBackend:
        """The solver of step 5's QP on every plane (qpsolvers' PIQP: hundreds of rows, where the projection's iterations
        may not converge), made on first use."""
        backend = getattr(self, "_planes_qp", None)
        if backend is None:
            backend = self._planes_qp = make_backend("qpsolvers:piqp")
            backend.setup(self._P)
        return backend

    def _planes_loop(
        self, step: StepRows, planes: Callable[[NDArray[np.float64]], tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]],
        names: tuple[str, ...], target: NDArray[np.float64], first: NDArray[np.float64],
        theta_hat: NDArray[np.float64], theta_ub: float, transported: TransportedSet | None, args: _K.BoundInputs | None,
        fault: str | None, start: float, rows_ns: int,
    ) -> FilterResult:
        """Step 5's search on box rows that are the largest of several planes per barrier (one per vertex of the box:
        :meth:`~iclsafe.dynamics.vertex_rows.VertexStepRows.planes`): the QP on every plane at once, built at the last
        answer, whose answer is checked by ``step``'s rows built there; the planes of a barrier that missed there ask its
        scaled miss more in the next QP (as step 2's backoff). The tangent of the largest plane alone (steps 2-4) would
        send each answer to another vertex's side; all planes together are the box's own model of the step. The planes
        are first built at ``first``."""
        clock = time.perf_counter_ns
        lo, hi = self.u_lower, self.u_upper
        u = np.minimum(np.maximum(first, lo), hi)
        best: tuple[float, NDArray[np.float64], SafetyProblem, NDArray[np.float64]] | None = None
        shift: NDArray[np.float64] | None = None
        built, solves, verified = 0, 0, False
        for _ in range(self.linearisations):
            started = clock()
            rows = step.at(u)
            A, value, row = planes(u)
            rows_ns += clock() - started
            built += 1
            problem, excess = self._linearised(rows, target, theta_hat, theta_ub, transported, names, args)
            scaled = excess / problem.scale
            worst = float(scaled.max()) if scaled.size else -np.inf
            if not math.isfinite(worst):
                break
            if best is None or worst < best[0]:
                best = (worst, u, problem, excess)
            if worst <= 0.0:
                verified = True
                break
            norm = np.linalg.norm(A, axis=1)
            norm = np.where(norm > 0.0, norm, 1.0)
            G = A / norm[:, None]
            b = (A @ u - value) / norm  # value_j + A_j (u' - u) <= 0, scaled to unit gradients
            # (per barrier: refined box rows may bring more planes at the next input)
            shift = np.zeros(scaled.size) if shift is None else shift + np.maximum(scaled, 0.0)
            shifted = b - shift[row]
            x, _ = self._planes_backend().solve(self._linear_cost(target), G, shifted, lo, hi)
            solves += 1
            if x is None or not _K.answer_holds(G, shifted, x, _FEASIBLE):
                break  # no input meets every plane: the box rows have none either
            u_next = np.minimum(np.maximum(x, lo), hi)
            if np.array_equal(u_next, u):
                break
            u = u_next
        if best is None:  # (non-finite rows at the first input: the mode's answer stands)
            rows = step.at(u)
            problem, excess = self._linearised(rows, target, theta_hat, theta_ub, transported, names, args)
            best = (np.inf, u, problem, excess)
        _, u, problem, excess = best
        status = "solved" if verified else "unverified"
        return self._result(u, problem.theta_con, problem.rows, lambda: problem, excess, target, verified, status, fault, names,
                            _Effort(built, solves, time.perf_counter() - start, rows_ns * 1e-9), may_raise=False)

    def _mode_step(
        self,
        builder: RowBuilder,
        u_nom: NDArray[np.float64],
        theta_hat: NDArray[np.float64],
        theta_ub: float,
        transported: TransportedSet | None,
    ) -> FilterResult:
        """Linearise, solve and check with the mode's rows (module doc, steps 1-4)."""
        start = time.perf_counter()
        clock = time.perf_counter_ns
        names = builder.names
        self._unverified = False  # a compiled path ended unverified: the Python loop redoes the step, with step 4
        args = self._bound_args(theta_hat, theta_ub, transported) if self._kernel is not None else None
        guard = self.guard_changes and self.mode is not Mode.ROBUST
        if args is not None and not guard and (whole := self._whole_step(builder, args, u_nom, names, start)) is not None:
            return whole
        context = self._context(args) if args is not None else self.context_reference(theta_hat, theta_ub, transported)
        started = clock()
        step = builder.prepare(context)
        if guard:
            step = GuardedStepRows(
                step, builder.prepare(self._robust_context), self.parameter_set, lambda phi: self.bound(phi, theta_hat, theta_ub, transported),
            )
        rows_ns = clock() - started
        target, fault = self._target(u_nom)
        backoff = self._backoff(u_nom, builder.n_rows)
        if not self._unverified and (fused := self._fused_step(step, args, target, backoff.copy(), names, fault, start, rows_ns)) is not None:
            return fused
        return self._python_loop(step, names, target, backoff, theta_hat, theta_ub, transported, args, fault, start, rows_ns)

    def _python_loop(
        self, step: StepRows, names: tuple[str, ...], target: NDArray[np.float64], backoff: NDArray[np.float64],
        theta_hat: NDArray[np.float64], theta_ub: float, transported: TransportedSet | None, args: _K.BoundInputs | None,
        fault: str | None, start: float, rows_ns: int,
    ) -> FilterResult:
        """:meth:`_step`'s loop (steps 2-3 of the module doc) in Python: every step the compiled paths do not take."""
        clock = time.perf_counter_ns
        lo, hi = self.u_lower, self.u_upper
        u_last = u = np.minimum(np.maximum(target, lo), hi)
        best: tuple[float, NDArray[np.float64], SafetyProblem, NDArray[np.float64]] | None = None
        previous: SafetyProblem | None = None
        missed = np.zeros(len(names), dtype=np.bool_)  # the rows that missed at an answer of this step
        status, solves, built, relaxed, verified = "nominal", 0, 0, 0, False
        models: list[SafetyProblem] = []
        for attempt in range(self.linearisations):
            started = clock()
            rows = step.at(u)
            rows_ns += clock() - started
            built += 1
            problem, excess = self._linearised(rows, target, theta_hat, theta_ub, transported, names, args)
            models.append(problem)
            if not math.isfinite(float(excess.sum())):
                # non-finite rows: the least-violation input of the finite ones (a fault, infeasible)
                x, status, _, fault = self._solve(problem)
                u = np.minimum(np.maximum(x, lo), hi)
                best = (np.inf, u, problem, np.nan_to_num(problem.excess(u), nan=np.inf))
                break
            scaled = excess / problem.scale
            worst = float(scaled.max()) if scaled.size else -np.inf
            if best is None or worst < best[0]:
                best = (worst, u, problem, excess)
            if worst <= 0.0:
                verified = True
                break
            if previous is not None:
                backoff, missed = _grown(backoff, scaled, previous.excess(u) / previous.scale, float(np.linalg.norm(u - u_last)), missed)
            if attempt == self.linearisations - 1 or relaxed >= 2:
                break  # (two relaxed solves: no input satisfies these rows, whatever the linearisation)
            x, qp_status, infeasible = self._solve_tightened(problem, backoff)
            solves += 1
            relaxed += int(infeasible)
            status = "solved" if qp_status == "nominal" else qp_status
            u_next = np.minimum(np.maximum(x, lo), hi)
            if np.array_equal(u_next, u):
                break  # the answer did not move: no other point to check
            previous, u_last, u = problem, u, u_next
        assert best is not None
        if not verified and self.restore and math.isfinite(best[0]):
            started = clock()
            restored = self._restored(step, best, models, target, theta_hat, theta_ub, transported, names, args)
            rows_ns += clock() - started
            if restored is not None:
                best, verified, status, built = restored[:4], True, "restored", built + restored[4]
        _, u, problem, excess = best
        seconds = time.perf_counter() - start
        return self._result(u, problem.theta_con, problem.rows, lambda: problem, excess, target, verified, status, fault, names,
                            _Effort(built, solves, seconds, rows_ns * 1e-9))

    def _restored(
        self, step: StepRows, best: tuple[float, NDArray[np.float64], SafetyProblem, NDArray[np.float64]], models: Sequence[SafetyProblem],
        target: NDArray[np.float64],
        theta_hat: NDArray[np.float64], theta_ub: float, transported: TransportedSet | None, names: tuple[str, ...], args: _K.BoundInputs | None,
    ) -> tuple[float, NDArray[np.float64], SafetyProblem, NDArray[np.float64], int] | None:
        """An input every row accepts when linearise-solve-check found none (module doc, step 4), as
        ``(largest scaled row, u, problem, excess)`` of its rows plus how many builds it took; ``None`` if the
        search finds none.

        ``best`` is the answer ``u_b`` with the smallest largest scaled miss ``e`` and its problem (the rows' model
        built at ``u_b``, scaled to unit input gradients, so ``e`` is a distance in ``u``); ``models`` every problem
        built this step: :meth:`_near_best`, then :meth:`_cutting_planes` from the target."""
        miss, u_best, _, _ = best
        G = np.vstack([m.G for m in models])
        b = np.concatenate([m.b for m in models])
        built = [0]

        def check(u: NDArray[np.float64]) -> tuple[_Accepted | None, SafetyProblem]:
            """The rows built at ``u``: ``(largest scaled row, u, problem, excess)`` if every row accepts it, and the problem."""
            built[0] += 1
            candidate, excess = self._linearised(step.at(u), target, theta_hat, theta_ub, transported, names, args)
            scaled = excess / candidate.scale
            if not (scaled.size == 0 or float(scaled.max()) <= 0.0):
                return None, candidate
            return (float(scaled.max()) if scaled.size else -np.inf, u, candidate, excess), candidate

        found = self._near_best(check, G, b, u_best, miss)
        if found is None:
            found = self._cutting_planes(check, G, b, np.minimum(np.maximum(target, self.u_lower), self.u_upper), miss)
        return None if found is None else (*found, built[0])

    def _near_best(
        self, check: Callable[[NDArray[np.float64]], tuple["_Accepted | None", SafetyProblem]], G: NDArray[np.float64],
        b: NDArray[np.float64], u_best: NDArray[np.float64], miss: float,
    ) -> "_Accepted | None":
        """Step 4's first search: the deepest input of the models within ``8 e`` of ``u_b``, then back towards ``u_b``
        at ``s = 1, 1/2, 1/4`` while the rows accept; the last accepted point."""
        radius = 8.0 * miss  # a trust region: the models hold near u_best
        u_deep = deepest_input(G, b, np.maximum(self.u_lower, u_best - radius), np.minimum(self.u_upper, u_best + radius), u_best)
        accepted = None
        if u_deep is not None:
            for s in (1.0, 0.5, 0.25):
                found, _ = check(np.minimum(np.maximum(u_best + s * (u_deep - u_best), self.u_lower), self.u_upper))
                if found is None:
                    break
                accepted = found
        return accepted

    def _cutting_planes(
        self, check: Callable[[NDArray[np.float64]], tuple["_Accepted | None", SafetyProblem]], G: NDArray[np.float64],
        b: NDArray[np.float64], start: NDArray[np.float64], miss: float,
    ) -> "_Accepted | None":
        """Step 4's second search, on the whole actuator box: the input nearest ``start`` (1-norm, each input scaled by ``sqrt(w_j)``) at least ``depth``
        inside every model built so far (:func:`nearest_inside`), the rows built there, and their model added to the
        others when they miss (a cutting-plane method: each model of rows convex in ``u`` lies below them, so the
        models together close in on where the rows hold). ``depth`` starts at ``e`` and is quartered after each
        program without an answer (0 once below ``1e-6 e``); at most :data:`CUTTING_PLANES` programs, answered or not.

        After a program without an answer, one more asks whether any input lies inside the models at all (depth 0),
        unless that is known for these models: if none does, none lies deeper either (``G u <= b - d`` is inside
        ``G u <= b``), so the search ends with the answer the remaining programs would give. It is not counted among
        the :data:`CUTTING_PLANES` (the search is the same). On the point mass's infeasible robust steps every search
        ran its 8 programs without an answer (1242 searches of a 30 s campaign episode); it now takes 2."""
        depth = miss
        inside_known = False  # some input is inside the models at depth 0 (cleared when a model is added)
        for _ in range(CUTTING_PLANES):
            u = nearest_inside(G, b - depth, self.u_lower, self.u_upper, start, self._metric_scale)
            if u is None:
                if depth == 0.0:
                    return None
                if not inside_known:
                    if nearest_inside(G, b, self.u_lower, self.u_upper, start, self._metric_scale) is None:
                        return None
                    inside_known = True
                depth = 0.0 if depth < 1e-6 * miss else 0.25 * depth
                continue
            found, candidate = check(u)
            if found is not None:
                return found
            G, b = np.vstack([G, candidate.G]), np.concatenate([b, candidate.b])
            inside_known = False
        return None

    def _fused_step(
        self, step: StepRows, args: _K.BoundInputs | None, target: NDArray[np.float64], backoff: NDArray[np.float64],
        names: tuple[str, ...], fault: str | None, start: float, rows_ns: int,
    ) -> FilterResult | None:
        """:meth:`_step`'s loop through compiled passes (:mod:`iclsafe.filter._step_kernel`; module doc, "Compiled
        step"), or ``None`` where it does not apply or the step left the usual path (then :meth:`_step` does it in
        Python, from its start). Its rows time is the preparation's."""
        backend = self._backend
        if args is None or not getattr(step, "has_arrays", False) or type(backend) is not ProjectionQP:
            return None
        loop = self._compiled_loop(step, args, target, backoff, backend.max_iter)
        return self._loop_result(loop, step.from_compiled, target, names, fault, start, rows_ns)

    def _whole_step(
        self, builder: RowBuilder, args: _K.BoundInputs, u_nom: NDArray[np.float64], names: tuple[str, ...], start: float,
    ) -> FilterResult | None:
        """:meth:`_step` as one compiled call (:func:`~iclsafe.filter._step_kernel.whole_step`) where the builder's
        whole step is compiled (:meth:`~iclsafe.dynamics.RowBuilder.step_arguments`) and the solver is, or ``None``
        (then :meth:`_step` goes on, from the context). Its rows time is the coordinates' (the rest is in the call)."""
        backend = self._backend
        if type(backend) is not ProjectionQP:
            return None
        started = time.perf_counter_ns()
        prepare_args = builder.step_arguments()
        if prepare_args is None:
            return None
        rows_ns = time.perf_counter_ns() - started
        target, fault = self._target(u_nom)
        box_lower, box_upper = self._box
        out = _S.whole_step(
            args, box_lower, box_upper, self._diameter, prepare_args, _S.Aim(target, self.input_weight, self.u_lower, self.u_upper, backend.max_iter),
            self._backoff(u_nom, builder.n_rows), self.linearisations,
        )
        python_calls.raise_pending()  # (what a barrier of the user's own raised inside the call)
        if out is None:
            return None

        def rows_at(u: NDArray[np.float64], arrays: RowArrays) -> ConstraintRows:
            return rows_from_arrays(u, arrays, out.h, out.psi, out.y, out.target)

        return self._loop_result(out.outcome, rows_at, target, names, fault, start, rows_ns)

    def _loop_result(
        self, loop: _S.StepOutcome, rows_at: Callable[[NDArray[np.float64], RowArrays], ConstraintRows], target: NDArray[np.float64],
        names: tuple[str, ...], fault: str | None, start: float, rows_ns: int,
    ) -> FilterResult | None:
        """The step's result from a compiled loop's :class:`~iclsafe.filter._step_kernel.StepOutcome`,
        ``rows_at(u, arrays)`` making the applied input's rows; ``None`` when the loop left the usual path."""
        usual, verified, built, solves, u, arrays, built_problem = loop
        if not usual:
            return None
        if not verified and self.restore:
            self._unverified = True
            return None
        theta_con, a, c, G, b, scale, unreachable, nominal_ok, excess = built_problem
        rows = rows_at(u, arrays)

        def problem() -> SafetyProblem:
            return SafetyProblem(
                P=self._P, q=self._linear_cost(target), G=G, b=b, lb=self.u_lower, ub=self.u_upper, u_nom=target, theta_con=theta_con, scale=scale,
                unreachable=unreachable, rows=rows, names=names, nominal_ok=bool(nominal_ok), a=a, c=c,
            )

        status = "nominal" if solves == 0 else "solved"
        seconds = time.perf_counter() - start
        return self._result(u, theta_con, rows, problem, excess, target, verified, status, fault, names, _Effort(built, solves, seconds, rows_ns * 1e-9))

    def _compiled_loop(
        self, step: StepRows, args: _K.BoundInputs, target: NDArray[np.float64], backoff: NDArray[np.float64], max_iter: int,
    ) -> _S.StepOutcome:
        """:func:`~iclsafe.filter._step_kernel.filter_step`'s loop in Python around its compiled passes, for rows whose
        build at an input is not one compiled call (rows built set by set: a class-K function or coordinate of the
        user's own)."""
        lo, hi, linearisations = self.u_lower, self.u_upper, self.linearisations
        aim = _S.Aim(target, self.input_weight, lo, hi, max_iter)
        missed = np.zeros(backoff.size, dtype=np.bool_)
        u = u_last = np.minimum(np.maximum(target, lo), hi)
        previous, best, built, solves, code = _NO_MODEL, None, 0, 0, _S.NEXT
        while code == _S.NEXT:
            rows = step.arrays_at(u)
            code, problem, worst, u_next = _S.attempt(
                rows, u, args, aim, backoff, missed, previous, u_last, built == 0, built + 1 == linearisations,
            )
            built, solves = built + 1, solves + int(code >= _S.STILL)
            if code == _S.UNUSUAL:
                return _S.StepOutcome(False, False, built, solves, u, rows, problem)
            if best is None or worst < best[0]:
                best = (worst, _S.StepOutcome(True, False, 0, 0, u, rows, problem))
            previous = _S.PassModel(problem.a, problem.c, problem.theta_con, problem.scale)
            u_last, u = u, u_next
        assert best is not None
        return best[1]._replace(verified=code == _S.VERIFIED, built=built, solves=solves)

    def _target(self, u_nom: NDArray[np.float64]) -> tuple[NDArray[np.float64], str | None]:
        """The input the step aims at: ``u_nom``, or when it is not finite the previous input (a fault, named)."""
        if math.isfinite(float(u_nom @ u_nom)):
            return u_nom, None
        lo, hi = self.u_lower, self.u_upper
        fault = f"non-finite nominal input {u_nom.tolist()}: the previous input is the target"
        middle = np.clip(np.zeros(lo.shape), lo, hi)  # (an input without limits: 0, or its one finite limit's side)
        middle[self._bounded] = 0.5 * (lo[self._bounded] + hi[self._bounded])
        return self._hold(middle, lo, hi), fault

    def _backoff(self, u_nom: NDArray[np.float64], n_rows: int) -> NDArray[np.float64]:
        """How much more than the rows say each solve asks of each scaled row, at first, shape ``(n_rows,)``:
        :func:`._kernels.start_backoff` of this step's input box (:func:`_grown` adds to it)."""
        out = np.empty(n_rows)
        _K.start_backoff(self.u_lower, self.u_upper, u_nom, out)
        return out

    def _result(
        self,
        u: NDArray[np.float64],
        theta_con: NDArray[np.float64],
        rows: ConstraintRows,
        problem: Callable[[], SafetyProblem],
        excess: NDArray[np.float64],
        target: NDArray[np.float64],
        verified: bool,
        status: str,
        fault: str | None,
        names: tuple[str, ...],
        effort: _Effort,
        may_raise: bool = True,
    ) -> FilterResult:
        """The step's outcome: ``u`` with the rows built at it, ``excess`` their exact value there (see :meth:`_step`),
        ``theta_con`` their bound; ``problem()`` makes the QP they came from (for :class:`NoSolutionFound`); ``effort``
        what it took."""
        built, solves, seconds, rows_seconds = effort
        lo, hi = self.u_lower, self.u_upper
        infeasible = not verified
        if infeasible and self.on_infeasible == "raise" and fault is None and may_raise:
            qp = problem()
            worst = int(np.argmax(excess / qp.scale))
            raise NoSolutionFound(
                qp, status,
                f"the safety QP has no solution that the rows accept after {built} linearisation(s) "
                f"(largest scaled miss {float(excess[worst] / qp.scale[worst]):.3g} on {names[worst] if names else 'a row'})",
            )
        if verified and built > 1 and status != "restored":
            status = "solved"  # (a relaxed answer that every row, built at it, accepts is a solution)
        if verified and status == "nominal":
            active = False
        else:
            _, active = _K.applied(u, lo, hi, target, lo, hi, self.active_tolerance)
            if infeasible and status in ("nominal", "solved"):
                status = "unverified"  # every QP was solved, but no answer passed the exact check
        slack = np.maximum(excess, 0.0) if infeasible else np.zeros(excess.size)
        return FilterResult(
            u=u.copy(), theta_con=theta_con, active=bool(active), infeasible=infeasible, slack=slack,
            status=status, solve_time=seconds, rows=rows, fault=fault, linearisations=built, solves=solves,
            rows_time=rows_seconds,
        )


def _input_limits(u_lower: ArrayLike, u_upper: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The actuator box as two float vectors (copies), checked: one length, no NaN, ``lower <= upper``."""
    lo, hi = np.asarray(u_lower, dtype=float).copy(), np.asarray(u_upper, dtype=float).copy()
    if lo.shape != hi.shape or lo.ndim != 1:
        raise ConfigurationError(f"u_lower and u_upper must be vectors of one length, got {lo.shape} and {hi.shape}")
    if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo > hi):
        raise ConfigurationError(f"actuator limits must satisfy u_lower <= u_upper (no NaN), got {lo.tolist()} and {hi.tolist()}")
    return lo, hi


def _input_weight(weight: ArrayLike | None, m: int) -> NDArray[np.float64]:
    """The QP's input weight, shape ``(m,)`` (ones for ``None``).

    Raises:
        ConfigurationError: Not ``m`` finite positive numbers.
    """
    if weight is None:
        w = np.ones(m)
    else:
        valid = f"input_weight must be {m} finite positive numbers (one per input)"
        if isinstance(weight, str):
            raise ConfigurationError(f"{valid}, got {weight!r} (a name such as 'inertia' is mujoco_scenario's, which computes the numbers)")
        try:
            w = np.array(weight, dtype=float)
        except (TypeError, ValueError):
            raise ConfigurationError(f"{valid}, got {weight!r}") from None
        if w.shape != (m,) or not (np.all(np.isfinite(w)) and np.all(w > 0.0)):
            raise ConfigurationError(f"{valid}, got {w.tolist()}")
    w.setflags(write=False)
    return w


def _oracle_truth(mode: Mode, theta_true: ArrayLike | None, dim: int) -> NDArray[np.float64] | None:
    """The true parameters an oracle filter knows, checked (``None`` for the other modes)."""
    if mode is not Mode.ORACLE:
        return None
    if theta_true is None:
        raise ConfigurationError("mode 'oracle' needs theta_true (it is a reference that knows the parameters)")
    truth = np.asarray(theta_true, dtype=float)
    if truth.shape != (dim,):
        raise ConfigurationError(f"theta_true must have shape ({dim},), got {truth.shape}")
    return truth


def _grown(
    backoff: NDArray[np.float64], scaled: NDArray[np.float64], predicted: NDArray[np.float64], step: float,
    repeated: NDArray[np.bool_],
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """The backoff for the next solve after a miss: the rows' model, built at the last input, predicted
    ``predicted`` (scaled) at this one and the rows built here say ``scaled``, over a move of ``step``.

    A first miss is taken for the curvature in ``u`` over that move: the next move is about as long as the
    misses (the largest, times 3 for safety), so the next answer should miss by about
    ``missed (3 max(miss) / step)^2``, and each row that missed asks that much more. A row that misses again
    (``repeated``: it missed at an earlier answer of this step) has a model wrong to first order, which a
    shorter move does not cure: a kink of its parameter bound in ``phi`` (the box's support function, the
    transported set's corners) or the slope in ``u`` of its parameter remainder, which the model leaves out;
    it asks its whole miss more. Never less than before. Returns the backoff and the rows that have missed."""
    missed = np.maximum(scaled - predicted, 0.0)
    largest = float(np.max(np.where(scaled > 0.0, scaled, 0.0)))
    growth = np.where(repeated, 1.0, min(1.0, (3.0 * largest / max(step, 1e-300)) ** 2))
    return np.maximum(backoff, np.where(scaled > 0.0, missed * growth, 0.0)), repeated | (scaled > 0.0)


def least_violation_input(
    G: NDArray[np.float64],
    b: NDArray[np.float64],
    lb: NDArray[np.float64],
    ub: NDArray[np.float64],
    start: NDArray[np.float64],
    scale: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    r"""The input of the box ``[lb, ub]`` nearest ``start`` among those with the smallest largest violation,
    without the QP solver.

    The fallback when the solver fails even on the relaxed QP, or when some rows are not finite (a
    fault: only the finite rows are given). Two linear programs, solved by SciPy's HiGHS
    (``scipy.optimize.linprog``): the least largest violation

    .. math::  t^* = \min_{u, t}\ t \quad\text{s.t.}\quad G u - b \le t\,\mathbf 1,\quad lb \le u \le ub,

    then the input nearest ``start`` (in the 1-norm, input ``j`` scaled by ``scale_j``, default ones) that keeps every
    row within ``max(t^*, 0)``:

    .. math::  \min_{u}\ \|u - \mathrm{start}\|_1 \quad\text{s.t.}\quad G u - b \le \max(t^*, 0),\quad lb \le u \le ub.

    (The first alone would push a feasible input as deep into the rows as the box allows: far from
    ``start``, and, when rows were left out as faults, into whatever those rows guarded.) An input
    without limits is searched within ``1e3 (1 + |start|)`` of ``start``. With scaled rows (unit
    ``||G_i||``) ``t^*`` is the distance beyond the worst row. If HiGHS fails, the first program's
    answer, or ``start`` clipped to the box (the second is :func:`nearest_inside`).
    """
    clipped = np.minimum(np.maximum(start, lb), ub)
    if G.shape[0] == 0:
        return clipped
    lo, hi = _search_box(lb, ub, clipped)
    if np.all(G @ clipped - b <= 0.0):
        return clipped
    deepest = _deepest(G, b, lo, hi)
    if deepest is None:
        return clipped
    least, worst = deepest
    allowance = max(worst, 0.0) + 1e-12 * (1.0 + float(np.abs(b).max()))
    nearest = nearest_inside(G, b + allowance, lb, ub, clipped, scale)
    return least if nearest is None else nearest


def nearest_inside(
    G: NDArray[np.float64], b: NDArray[np.float64], lb: NDArray[np.float64], ub: NDArray[np.float64], start: NDArray[np.float64],
    scale: NDArray[np.float64] | None = None,
) -> NDArray[np.float64] | None:
    r"""The input of the box ``[lb, ub]`` nearest ``start`` in the (scaled) 1-norm with ``G u <= b``:

    .. math::  \min_{u}\ \sum_j s_j |u_j - \mathrm{start}_j| \quad\text{s.t.}\quad G u \le b,\quad lb \le u \le ub

    (``s = scale``, shape ``(m,)``, default ones; SciPy's HiGHS; an unlimited input is searched within ``1e3 (1 + |start|)`` of ``start``), or ``None`` if no
    input satisfies the rows or HiGHS fails.
    """
    from scipy.optimize import linprog

    clipped = np.minimum(np.maximum(start, lb), ub)
    lo, hi = _search_box(lb, ub, clipped)
    m = lo.size
    eye = np.eye(m)
    result = linprog(  # variables (u, s): min sum s  s.t.  G u <= b,  +-(u - start) <= s
        np.r_[np.zeros(m), np.ones(m) if scale is None else scale],
        A_ub=np.vstack([np.hstack([G, np.zeros((G.shape[0], m))]), np.hstack([eye, -eye]), np.hstack([-eye, -eye])]),
        b_ub=np.r_[b, clipped, -clipped], bounds=[*zip(lo, hi), *[(0.0, None)] * m], method="highs",
    )
    if result.status != 0 or not np.all(np.isfinite(result.x)):
        return None
    return np.minimum(np.maximum(result.x[:m], lo), hi)


def deepest_input(
    G: NDArray[np.float64], b: NDArray[np.float64], lb: NDArray[np.float64], ub: NDArray[np.float64], start: NDArray[np.float64],
) -> NDArray[np.float64] | None:
    r"""The input of the box ``[lb, ub]`` deepest inside the (scaled) rows ``G u <= b``: the answer of

    .. math::  \min_{u, t}\ t \quad\text{s.t.}\quad G u - b \le t\,\mathbf 1,\quad lb \le u \le ub

    (SciPy's HiGHS; an unlimited input is searched within ``1e3 (1 + |start|)`` of ``start``), or ``None`` if no
    input has ``t < 0`` or HiGHS fails. With unit ``||G_i||``, ``-t`` is the input's distance inside the nearest row.
    """
    if G.shape[0] == 0:
        return None
    clipped = np.minimum(np.maximum(start, lb), ub)
    deepest = _deepest(G, b, *_search_box(lb, ub, clipped))
    return None if deepest is None or deepest[1] >= 0.0 else deepest[0]


def _search_box(lb: NDArray[np.float64], ub: NDArray[np.float64], start: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The box the linear programs search: ``[lb, ub]``, an unlimited side ``1e3 (1 + |start|)`` from ``start``."""
    reach = 1e3 * (1.0 + np.abs(start))
    return np.where(np.isfinite(lb), lb, start - reach), np.where(np.isfinite(ub), ub, start + reach)


def _deepest(G: NDArray[np.float64], b: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64]) -> tuple[NDArray[np.float64], float] | None:
    """``(u, t)`` of :func:`deepest_input`'s program on the finite box ``[lo, hi]``; ``None`` if HiGHS fails."""
    from scipy.optimize import linprog

    m = lo.size
    result = linprog(
        np.r_[np.zeros(m), 1.0], A_ub=np.hstack([G, -np.ones((G.shape[0], 1))]), b_ub=b,
        bounds=[*zip(lo, hi), (None, None)], method="highs",
    )
    if result.status != 0 or not np.all(np.isfinite(result.x)):
        return None
    return np.minimum(np.maximum(result.x[:m], lo), hi), float(result.x[m])
