r"""Barrier rows for an effective inertia that is affine in the unknowns, exact for MuJoCo's step to first order
in ``theta - theta_ref`` and bounded beyond it.

The step (:mod:`iclsafe.dynamics.rigid_body`): ``M_e(theta) a = B u + f_0 - C theta`` with
``M_e(theta) = M_f + sum_j theta_j M_j``, then ``v' = v + dt a``, ``q' = q + dt v'``. Section 1 of
:mod:`iclsafe.dynamics.euler_lagrange_rows` (the discrete lifting ``psi`` and its target ``T``) holds as it is;
what differs is how the step depends on ``theta``.

**The reference step.** ``M_r = M_e(theta_ref)`` (``theta_ref`` of the :class:`~iclsafe.dynamics.BoundContext`),
``a_0 = M_r^{-1} (B u_0 + f_0 - C theta_ref)``, ``q_0' = q + dt (v + dt a_0)``, ``g = dH/dq (q_0')``,
``w = M_r^{-1} g`` and ``F_0 = ((1 + lambda dt) H(q_0') - H(q))/dt``, ``psi'`` under ``u_0`` and ``theta_ref``.

**The gap.** With ``Delta = theta - theta_ref`` and ``Delta_M = sum_j Delta_j M_j``, the true acceleration
``a = a_0 + eta`` has ``M_e(theta) eta = -Phi Delta``, ``Phi_j = C_j + M_j a_0``. From
``M_e^{-1} = M_r^{-1} - M_r^{-1} Delta_M M_e^{-1}``,

.. math::  g^T\eta = -w^T\Phi\,\Delta - (\Delta_M w)^T\eta, \qquad
           \psi' - T = F_0 - T - (1+\lambda dt)\,dt\,w^T\Phi\,\Delta - (1+\lambda dt)\,dt\,(\Delta_M w)^T\eta + (1+\lambda dt) R_2/dt,

``R_2 = H(q_0' + dt^2 eta) - H(q_0') - dt^2 g^T eta``. The row ``a^T u + phi^T theta + c <= 0`` keeps the first
three terms, ``a = (1+lambda dt) dt B^T w`` (``dF_0/du``), ``phi = -(1+lambda dt) dt Phi^T w`` and
``c = F_0 - T - a^T u_0 - phi^T theta_ref + remainder``; ``remainder`` bounds the last two for the true ``theta``,
which lies in the context's box ``|Delta_j| <= delta_j``.

**The metric.** Let ``F`` be a matrix the truth's effective inertia is never below, ``M_e(theta) >= F``. With
``|M_j|`` the matrix ``M_j`` with its eigenvalues made positive, ``Delta_j M_j <= delta_j |M_j|``, so every
``theta`` of the box has ``M_r - S <= M_e(theta) <= M_r + S = U``, ``S = sum_j delta_j |M_j|``. ``F`` is
whichever of ``(1 - eps_M) M_r`` (``eps_M = sum_j delta_j ||M_r^{-1/2} M_j M_r^{-1/2}||_2``), ``M_r - S`` (both
tend to ``M_r`` as the box shrinks) and ``M_e(floor)`` (:class:`~iclsafe.dynamics.RigidBodyDynamics`'s
``inertia_floor``, the body without its payload: a physically consistent payload adds a positive semi-definite
inertia) has the largest ``mu = lambda_min(M_r^{-1/2} F M_r^{-1/2})``. Then ``M_e^{-1} <= F^{-1}`` and,
writing ``||x||_F = sqrt(x^T F^{-1} x)``, the Cauchy-Schwarz inequality in the inner product of ``M_e^{-1}`` gives

- ``|(Delta_M w)^T eta| = |(Delta_M w)^T M_e^{-1} Phi Delta| <= max ||Delta_M w||_F * G``, with
  ``G = max ||Phi Delta||_F``: second order in ``delta``;
- the whole gap at once, ``|g^T eta| <= ||g||_F G`` (first order, but needing no first-order term: such a row has
  ``phi = 0``);
- the midpoint: with also ``M_e(theta) <= U``, ``U^{-1} <= M_e^{-1} <= F^{-1}``, so ``M_e^{-1} = N + E`` with
  ``N = (F^{-1} + U^{-1})/2`` and ``-A <= E <= A``, ``A = (F^{-1} - U^{-1})/2``; for such ``E``,
  ``|x^T E y| <= ||x||_A ||y||_A`` (``||x||_A = sqrt(x^T A x)``, ``A`` an inverse inertia as ``F^{-1}`` is in ``||.||_F``: ``A^{-1/2} E A^{-1/2}`` has norm at most 1). Hence
  ``g^T eta = -g^T N Phi Delta - g^T E Phi Delta``: the first term is linear in ``Delta`` and kept in ``phi``
  (``phi = -(1+lambda dt) dt Phi^T N g``), the second is at most ``||g||_A max ||Phi Delta||_A``. Its remainder is at
  most half the whole-gap bound (``A <= F^{-1}/2``), and it tends to the first-order row as the box shrinks
  (``N -> M_r^{-1}``, ``A -> 0``). Each row takes the least of the three (all sound);
- ``|R_2| <=`` the barrier's curvature bound (:meth:`~iclsafe.barriers.Barrier.derivative_bounds`) for joint
  displacements ``dt^2 |eta_k|``, with ``|eta_k| <= min(||e_k||_F G, sum_j |X_kj| delta_j + max ||Delta_M M_r^{-1}
  e_k||_F G, |N Phi|_k delta + ||e_k||_A max ||Phi Delta||_A)`` (``X = M_r^{-1} Phi``).

The maxima are over the box, at its vertices (the norm of a linear map of ``Delta`` is convex:
:func:`box_norm_max`, exact for up to 10 parameters, groups of 10 added beyond). The first-order row's remainder
vanishes quadratically with ``delta``: as the certificate shrinks ``icl`` tends to ``oracle``, where the row is
MuJoCo's step at ``u_0``. If no ``F`` is positive definite (no floor, ``eps_M >= 1`` and ``M_r - S`` indefinite) the allowed parameters
include inertias these bounds cannot tell from singular: every row's remainder is ``inf`` (the filter finds no
input and the fail-safe acts). ``phi`` and ``c`` move with ``u`` through ``a_0``:
``d phi_j/du = -(1+lambda dt) dt K^T M_j w`` (``K = M_r^{-1} B``; ``N g`` in place of ``w`` for a midpoint row, 0 for a
whole-gap row) and ``dc/du = -(d phi/du)^T theta_ref`` plus the remainder's slope through ``G`` and ``max ||Phi Delta||_A``
(``Phi Delta`` moves with ``u`` as ``(sum_j Delta_j M_j) K``, taken at each bound's maximising vertex:
:func:`~iclsafe.dynamics._rigid_body_kernels._gap_slope`); the rest of it (the curvature term, ``g``'s motion) is left out of that model
(the filter checks every input it applies with the rows built there).

**How tight, measured** (the 7-joint arm at rest at its home pose, a 0-3 kg payload in a 10 cm box, dampings in
``[0, 2]``, the whole box allowed), against the largest true change of ``psi`` over the box's consistent
payloads: 2.4x (the table), 2.8x (the sphere), 1.4-4.5x (joints 1-6) and 14-15x (joint 7) above it (before the
midpoint bound: 2.6x, 4.0x, 1.7-9x, 22-23x). The rest of the gap is Cauchy-Schwarz over a box that also holds
inconsistent payloads: the payload's weight is a large torque on the joints near the base, and ``||.||_A`` cannot tell
how little of it reaches the wrist.
"""

from __future__ import annotations

import copy
import operator
from collections.abc import Sequence
from typing import Any, cast

import numpy as np
from numpy.typing import NDArray

from ..barriers import BarrierSet
from ..exceptions import ConfigurationError
from . import _rigid_body_kernels as RK
from ._rigid_body_kernels import box_norm_vertices
from .euler_lagrange_rows import EulerLagrangeRowBuilder, EulerLagrangeStepRows, _FusedStepRows
from .forms import RigidBodyForm
from ..rows import BoundContext, RowArrays, StepRows, rows_from_arrays
from ..rows.contract import ConstraintRows
from .vertex_rows import VertexStepRows

__all__ = ["RigidBodyRowBuilder", "RigidBodyStepRows", "box_norm_max", "box_norm_vertices"]


class RigidBodyRowBuilder(EulerLagrangeRowBuilder):
    """Discrete-step rows of barrier sets on a :class:`~iclsafe.dynamics.RigidBodyDynamics` (module docstring).

    The barrier sets, their coordinates and targets are handled as by :class:`EulerLagrangeRowBuilder` (every set in
    one compiled call where the sets are fused, else set by set); the step's dependence on ``theta`` is the general
    affine one of this module, in the kernels of :mod:`iclsafe.dynamics._rigid_body_kernels`.
    """

    def __init__(self, dynamics: RigidBodyForm, barrier_sets: Sequence[BarrierSet], *, compiled: bool = True) -> None:
        super().__init__(dynamics, barrier_sets, compiled=compiled)  # type: ignore[arg-type]  # (its overrides read the rest)

    def prepare(self, context: BoundContext) -> EulerLagrangeStepRows:
        """The rows of the state at the last ``update`` for ``context``: one compiled call per input where the sets are
        fused (:meth:`step_arguments`), else :class:`RigidBodyStepRows`.

        Raises:
            ConfigurationError: The effective inertia factors neither at ``context.theta_ref`` nor on the way to the
                inertia floor.
        """
        if self._fused is not None:
            return _FusedRigidStepRows(self, context)
        return RigidBodyStepRows(self, context)

    def box_rows(self, context: BoundContext, level: int = 0) -> StepRows | None:
        """Where the dynamics know their payloads' consistent set (:attr:`~iclsafe.dynamics.RigidBodyDynamics.payload`):
        these rows over the pieces of the payload's mass, each piece's box holding only the payloads of that mass that
        lie in the context's box, at each damping vertex (a damping is a rank-one update of the effective inertia here
        as in :mod:`~iclsafe.dynamics.vertex_rows`, so the next configuration lies in the hull of the damping vertices'
        at every payload); ``level`` 1 cuts the pieces of missed barriers. ``None``: no payload set, known parameters,
        or above level 1. (A body's parameters enter as matrices of rank up to six, so they get no vertex argument:
        each piece keeps this form's own remainder, smaller on a narrower box.)"""
        if cast(RigidBodyForm, self.dynamics).payload is None or context.known or level not in (0, 1):
            return None
        rows = VertexStepRows(RigidBodyStepRows(self, context), context, refine=level == 1)
        return rows if rows.pieces else None  # (none: no consistent payload in the context's box)

    def row_scale(self, theta: NDArray[np.float64]) -> float:
        """These rows are ``psi' - target`` itself (module docstring)."""
        return 1.0

    def rigid_model(self, q: NDArray[np.float64] | None = None, v: NDArray[np.float64] | None = None) -> RK.RigidModel:
        """The dynamics at their last update as the kernels read them (:class:`~iclsafe.dynamics._rigid_body_kernels.RigidModel`:
        the dynamics' own arrays, refilled in place at each update), with the state ``q``, ``v`` if given."""
        dyn = cast(RigidBodyForm, self.dynamics)
        floor = dyn.inertia_floor
        return RK.RigidModel(
            dyn.M_f, dyn.M_theta, dyn.C_theta, dyn.f_0, dyn.configuration if q is None else q, dyn.velocity if v is None else v, dyn.B,
            np.zeros(dyn.M_theta.shape[0]) if floor is None else np.ascontiguousarray(floor, dtype=float), floor is not None, dyn.dt,
        )

    def step_arguments(self) -> tuple[Any, ...] | None:
        """:func:`~iclsafe.rows.compiled.prepare_rows`' arguments before ``theta_ref`` for the state at the last update
        (a :class:`~iclsafe.dynamics._rigid_body_kernels.RigidPrepare`) where the sets are fused, else ``None``."""
        return self._fused_arguments() if self._fused is not None else None

    def _fused_arguments(self) -> tuple[Any, ...]:
        table, dyn = self._fused, cast(RigidBodyForm, self.dynamics)
        assert table is not None
        self.fill_coordinates()
        # the dynamics' arrays are filled in place at each update: the structure is made again only when one was replaced
        state = (dyn.M_f, dyn.M_theta, dyn.C_theta, dyn.f_0, dyn.configuration, dyn.velocity, dyn.B, dyn.inertia_floor)
        cached = self._step_arguments
        if cached is None or not all(map(operator.is_, state, cached[0])):
            arguments = RK.RigidPrepare(self.row_table(), table.buffers(), self.rigid_model(), self._kinematics_arguments(), self._chains)
            self._step_arguments = cached = state, arguments
        return cached[1]


def box_norm_max(Z: NDArray[np.float64], deviation: NDArray[np.float64]) -> NDArray[np.float64]:
    """An upper bound on ``max ||Z x||`` over the box ``|x_j| <= deviation_j``, for a stack of matrices ``Z``
    (shape ``(..., n, p)``; the result has shape ``(...)``).

    A norm of a linear map is convex, so its maximum over a box is at a vertex: every vertex of each group of at
    most 10 consecutive coordinates (``2^9`` up to sign, visited in Gray-code order so that each costs ``O(n)``),
    the groups' maxima added (the triangle inequality; exact for one group). Compiled
    (:func:`~iclsafe.dynamics._rigid_body_kernels.box_norm_stack`).
    """
    Z = np.asarray(Z, dtype=float)
    stack = np.ascontiguousarray(Z.reshape((-1,) + Z.shape[-2:]))
    return np.asarray(RK.box_norm_stack(stack, np.ascontiguousarray(deviation, dtype=float))).reshape(Z.shape[:-2])


def _not_factored(theta: NDArray[np.float64]) -> str:
    return (
        f"the effective inertia at the parameters {np.asarray(theta).tolist()} is not positive definite, nor on the way from them to "
        "the inertia floor (or the dynamics have no floor); Theta and the inertia floor must hold physically meaningful parameters "
        "(positive masses and inertias)"
    )


def _context_of(ref: RK.RigidReference) -> BoundContext:
    """The context the rows use (the caller's, or moved toward the floor and widened: :func:`~iclsafe.dynamics._rigid_body_kernels.rigid_reference`)."""
    return BoundContext(ref.theta_ref, ref.deviation, float(ref.deviation_norm), ref.theta_lower)


class RigidBodyStepRows(EulerLagrangeStepRows):
    """The rows of one step of a :class:`RigidBodyRowBuilder`, as functions of the input, with the barriers evaluated set by
    set (the box rows' base, and the rows of a builder whose sets are not fused); :attr:`context` is the one the rows
    use (moved toward the inertia floor where ``M_e`` does not factor at the given reference)."""

    def __init__(self, builder: RigidBodyRowBuilder, context: BoundContext) -> None:
        self.builder = builder
        self._barrier_state()
        dyn = cast(RigidBodyForm, builder.dynamics)
        shared = builder.rigid_model(self.q, self.v)
        # this step's own copies of what the next update refills (with_context and the rows at an input read them)
        self._rigid_model = shared._replace(M_f=dyn.M_f.copy(), M_theta=dyn.M_theta.copy(), C_theta=dyn.C_theta.copy(), f_0=dyn.f_0.copy())
        self._prepare(context)

    def with_context(self, context: BoundContext) -> "RigidBodyStepRows":
        """The same state's rows for another ``context`` (the barrier values now are shared, not recomputed)."""
        other = copy.copy(self)
        other._prepare(context)
        return other

    def _prepare(self, context: BoundContext) -> None:
        """Everything that depends on the context (:func:`~iclsafe.dynamics._rigid_body_kernels.rigid_reference`)."""
        def contiguous(x: Any) -> NDArray[np.float64]:
            return np.ascontiguousarray(x, dtype=float)

        ref = RK.rigid_reference(self._rigid_model, contiguous(context.theta_ref), contiguous(context.deviation), float(context.deviation_norm),
                                 contiguous(context.theta_lower))
        if not ref.factored:
            raise ConfigurationError(_not_factored(context.theta_ref))
        self._rigid_ref = ref
        self.context = _context_of(ref)
        self.known = self.context.known
        n, nv = self.builder.n_rows, self.builder.dynamics.model.nv
        self._h1, self._grad1, self._curvature = np.empty(n), np.empty((n, nv)), np.zeros(n)

    @property
    def mu(self) -> float:
        """``mu = lambda_min(M_r^{-1/2} F M_r^{-1/2})`` of the bound ``M_e(theta) >= F`` the rows use (``<= 0``: none is
        usable and every remainder is ``inf``)."""
        return float(self._rigid_ref.mu)

    def at(self, u: NDArray[np.float64]) -> ConstraintRows:
        """The rows linearised at ``u`` (module docstring)."""
        return self.at_with_reach(u)[0]

    def at_with_reach(self, u: NDArray[np.float64]) -> tuple[ConstraintRows, NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`at`, with where the step can end: ``(rows, q_1, reach)``, ``q_1`` the next configuration under ``u`` at
        ``theta_ref`` and ``reach = dt^2 |eta|``'s bound per joint over the context's parameters (shape ``(nv,)`` each)."""
        u = np.ascontiguousarray(u, dtype=float)
        reach = RK.rigid_step(u, self._rigid_model, self._rigid_ref)
        h1, grad1, curvature = self.barriers_at(reach.q1, reach.reach)
        arrays: RowArrays = RK.rigid_assemble(u, self._rigid_model, self._rigid_ref, reach, self.h, self.target, h1, grad1, curvature, self.builder._lift)
        return rows_from_arrays(u, arrays, self.h, self.psi, self.y, self.target), reach.q1, reach.reach


class _FusedRigidStepRows(_FusedStepRows):
    """The rows of one step of a :class:`RigidBodyRowBuilder` whose sets are fused: the step before the input and the
    rows at each input one compiled call each (:func:`~iclsafe.dynamics._rigid_body_kernels.rigid_prepare`,
    :func:`~iclsafe.dynamics._rigid_body_kernels.rigid_rows`); :attr:`context` as :class:`RigidBodyStepRows`'."""

    def __init__(self, builder: RigidBodyRowBuilder, context: BoundContext) -> None:
        try:
            super().__init__(builder, context)  # type: ignore[arg-type]
        except ConfigurationError as error:
            if str(error) != RK.NOT_FACTORED:
                raise
            raise ConfigurationError(_not_factored(context.theta_ref)) from None
        self.context = _context_of(cast(RK.RigidRowsAt, self.compiled_rows).ref)
        self.known = self.context.known
