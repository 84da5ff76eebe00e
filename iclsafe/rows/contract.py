"""The row contract in Python: the constraint rows of one step, what the rows may assume, and the builder ABC.

The dynamics forms (:mod:`iclsafe.dynamics`) implement :class:`RowBuilder` and :class:`StepRows`; the safety filter
(:mod:`iclsafe.filter`) uses them through this module only."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from .compiled import RowArrays


class ConstraintRows(NamedTuple):
    r"""The barrier rows of one step, linearised at one input ``u_0``, one row per barrier:

    .. math::  a_i^T u + \phi_i^T \theta + c_i \le 0, \qquad i = 1..d.

    ``theta`` is unknown; the safety filter replaces :math:`\phi_i^T\theta` by an upper
    bound ``theta_con_i`` (eq. 17) that holds for every ``theta`` it cannot exclude.

    **Exact at the input they were built for.** At ``u = u_0`` the row, with that bound, is an
    upper bound on what the plant's next step does to barrier ``i``: if it holds there,
    ``psi_i`` after the step is at most ``target_i`` and ``h_i`` stays nonpositive, for every
    ``theta`` the bound covers (see the row builders). Away from ``u_0`` the row is the first-order
    model of that bound in ``u`` (the filter uses it to find an input, then builds the rows at
    that input to check it).

    Attributes:
        a: Input coefficients, shape ``(d, m)``.
        phi: Coefficients of the unknown parameters, shape ``(d, p)``.
        c: Known part, shape ``(d,)``, including :attr:`remainder`.
        h: Position-level barrier values ``h_i`` now (the paper's ``B_i``), shape ``(d,)``.
        psi: The function each row keeps nonpositive, now: the discrete lifting
            ``psi_i = (h_i - h_i^-)/dt + lambda h_i`` for relative degree 2 (``h_i^-`` the
            value one step back), ``h_i`` itself for relative degree 1. Shape ``(d,)``.
        y: The coordinates of every barrier set now, concatenated in order (for recording
            the point the barriers see), shape ``(sum k_s,)``.
        target: The most ``psi_i`` may be after the step: every row that holds keeps
            ``psi_i <= target_i`` and ``h_i <= 0`` after the step. Shape ``(d,)``.
        remainder: The part of ``c`` that bounds what the row's linear dependence on ``theta``
            leaves out (second order in ``theta - theta_ref``), shape ``(d,)``, ``>= 0``; zero
            when the parameters are known.
        psi_next: ``psi_i`` after the step under ``u_0`` and the reference parameters
            ``theta_ref`` (the model's prediction; the true value for known parameters), shape ``(d,)``;
            ``None`` for rows made by hand.
        phi_u: ``d phi_i / d u`` at the input the rows were built for, shape ``(d, p, m)``: how the
            uncertain term's coefficients move with the input (the filter's first-order model of the
            bound ``theta_con_i(phi_i(u))`` uses it); ``None``: they do not move.
        c_u: ``d c_i / d u`` at the same input, shape ``(d, m)``; ``None``: ``c`` does not move. The rigid-body
            rows' includes the slope of :attr:`remainder` but for its curvature term (the barriers' second-order
            bound over the step's reach, a few 1e-6 of the row's slope on the payload arm); the Euler-Lagrange and paper-form rows leave the
            remainder's slope out (the filter's model of the row in ``u`` is then first order in all but the
            remainder; the exact check at the input found covers it). ``tests/test_row_slopes.py`` checks each.
        u_lin: The input the rows were built for, shape ``(m,)`` (``None`` for rows made by hand).
    """

    a: NDArray[np.float64]
    phi: NDArray[np.float64]
    c: NDArray[np.float64]
    h: NDArray[np.float64]
    psi: NDArray[np.float64]
    y: NDArray[np.float64]
    target: NDArray[np.float64]
    remainder: NDArray[np.float64]
    psi_next: NDArray[np.float64] | None = None
    phi_u: NDArray[np.float64] | None = None
    c_u: NDArray[np.float64] | None = None
    u_lin: NDArray[np.float64] | None = None


@dataclass(frozen=True)
class BoundContext:
    """What the rows of one step may assume about the unknown parameters.

    The safety filter makes it from its mode (robust, icl, oracle), the estimate and the
    certificate; the rows are linearised in ``theta`` at :attr:`theta_ref` and bound what that
    leaves out over every ``theta`` allowed here.

    Attributes:
        theta_ref: Where the rows are linearised, inside ``Theta``, shape ``(p,)``
            (robust: the centre of ``Theta``; icl: ``theta_hat`` projected into ``Theta``;
            oracle: the truth).
        deviation: ``|theta_j - theta_ref_j| <= deviation_j`` for every ``theta`` the filter
            cannot exclude, shape ``(p,)``.
        deviation_norm: ``||theta - theta_ref|| <= deviation_norm`` for the same ``theta``.
        theta_lower: A lower bound on each parameter over the same set, shape ``(p,)``
            (the mass must stay positive).
    """

    theta_ref: NDArray[np.float64]
    deviation: NDArray[np.float64]
    deviation_norm: float
    theta_lower: NDArray[np.float64]

    @property
    def known(self) -> bool:
        """The set is one point: the parameters are known (``oracle``)."""
        if self.deviation_norm > 0.0:
            return False
        return not bool((self.deviation > 0.0).any())


def rows_from_arrays(
    u: NDArray[np.float64], arrays: RowArrays, h: NDArray[np.float64], psi: NDArray[np.float64],
    y: NDArray[np.float64], target: NDArray[np.float64],
) -> ConstraintRows:
    """The rows at ``u`` from their array form there (:class:`~iclsafe.rows.compiled.RowArrays`,
    :meth:`StepRows.arrays_at`) and the step's ``h``, ``psi``, ``y`` and ``target``."""
    return ConstraintRows(
        a=arrays.a, phi=arrays.phi, c=arrays.c, h=h, psi=psi, y=y, target=target, remainder=arrays.remainder,
        psi_next=arrays.psi_next, phi_u=arrays.phi_u, c_u=arrays.c_u, u_lin=u,
    )


class StepRows(ABC):
    """The rows of one step as a function of the input (made by :meth:`RowBuilder.prepare`).

    Attributes:
        h, psi, target: As in :class:`ConstraintRows` (they do not depend on the input).
        has_arrays: :meth:`arrays_at` gives the rows at an input as plain arrays (the safety filter then
            drives its step through compiled calls, and :meth:`from_compiled` makes the applied input's rows).
        compiled_rows: When the rows at any input are moreover one compiled call, its arguments after ``u``
            (:func:`iclsafe.rows.compiled.rows_at`'s ``at``, which :meth:`arrays_at` then passes it); ``None`` otherwise.
        crossing: The ``psi'`` at which the step ends on each barrier, shape ``(d,)``: ``-H/dt`` for the lifted rows
            (``(1 + lambda dt) H(q') = H(q) + dt psi'``); ``None`` where the rows do not say
            (:class:`~iclsafe.filter.guarded_rows.GuardedStepRows` needs it).
    """

    h: NDArray[np.float64]
    psi: NDArray[np.float64]
    target: NDArray[np.float64]
    crossing: NDArray[np.float64] | None = None
    has_arrays: bool = False
    compiled_rows: tuple | None = None  # type: ignore[type-arg]

    @abstractmethod
    def at(self, u: NDArray[np.float64]) -> ConstraintRows:
        """The rows linearised at the input ``u`` (shape ``(m,)``), exact there."""

    def arrays_at(self, u: NDArray[np.float64]) -> RowArrays:
        """The rows at ``u`` as :class:`~iclsafe.rows.compiled.RowArrays` (only with :attr:`has_arrays`)."""
        raise NotImplementedError(f"{type(self).__name__} has no array form of its rows")

    def from_compiled(self, u: NDArray[np.float64], out: RowArrays) -> ConstraintRows:
        """The rows at ``u`` from :meth:`arrays_at`'s output there (only with :attr:`has_arrays`)."""
        raise NotImplementedError(f"{type(self).__name__} has no array form of its rows")


class RowBuilder(ABC):
    """Builds the constraint rows of a fixed list of barrier sets, at the last ``Dynamics.update``.

    Made by :meth:`iclsafe.dynamics.Dynamics.bind`; the closed loop holds it. Each step the
    safety filter calls :meth:`prepare` once, then :meth:`StepRows.at` for every input it
    tries (the input it applies among them).

    Attributes:
        names: Name of each row's barrier, in order.
    """

    names: tuple[str, ...]

    @property
    def n_rows(self) -> int:
        return len(self.names)

    @abstractmethod
    def prepare(self, context: BoundContext) -> StepRows:
        """The rows of the current state for every ``theta`` that ``context`` allows, as functions of the input."""

    def box_rows(self, context: BoundContext, level: int = 0) -> StepRows | None:
        """Other rows of the current state, sound for every ``theta`` of the context's box and built to be as tight as the
        box where :meth:`prepare`'s rows are not (e.g. from the box's vertices: :mod:`~iclsafe.dynamics.vertex_rows`);
        the safety filter tries them, beside :meth:`prepare`'s, on steps those find infeasible, ``level = 0, 1, ...``
        (finer and costlier) until one finds an input or a level returns ``None``. ``None`` (the default): there are
        none."""
        return None

    def input_box(self) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """The input box at the state of the last update, ``(lower, upper)`` ``(m,)``, where it moves with the state
        (a force-limited servo: the controls whose force MuJoCo does not clip); ``None`` (the default): the filter's
        own box, fixed."""
        return None

    def step_arguments(self) -> tuple[Any, ...] | None:
        """When the whole step's rows are compiled (no Python between the inputs tried; MuJoCo's kinematics, where the
        rows need them, called from compiled code): the arguments of :func:`~iclsafe.rows.compiled.prepare_rows`
        before ``theta_ref``, for the state at the last update, and the safety filter runs the step (context, rows,
        QPs, checks) as one compiled call
        (:func:`~iclsafe.filter._step_kernel.whole_step`); ``None`` (the default): it goes through :meth:`prepare`."""
        return None

    def rows(self, context: BoundContext, u: NDArray[np.float64]) -> ConstraintRows:
        """``prepare(context).at(u)``: the rows at the current state, linearised at ``u``."""
        return self.prepare(context).at(np.asarray(u, dtype=float))
