"""The filter's linearise-solve-check loop (:meth:`SafetyFilter._step`) as one compiled call.

For a step whose rows at any input are one compiled call (an Euler-Lagrange builder whose coordinates
are all affine and whose barriers are all built in: :meth:`~iclsafe.rows.RowBuilder.step_arguments`)
and the filter's compiled solver (:class:`~iclsafe.filter.ProjectionQP`), the whole of
:meth:`SafetyFilter._step` runs here (:func:`whole_step`): the context, the rows' preparation, then the
loop (:func:`filter_step`): the rows at an input, their bound and scaled QP, the exact check, the
backoff after a miss, the tightened solve, the next input. Rows that need MuJoCo or Python at each
input take :func:`attempt` alone, one pass per call. It is the same functions in the same
order as the Python loop; anything the usual path does not cover (a non-finite row, an unreachable
row, a solve that finds no input) ends the call with ``USUAL = False`` and the Python loop does the
step instead, from its start.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .._borrow import borrow
from .._jit import inline_jit, jit
from .._linalg import mv
from ..rows.compiled import RowArrays, prepare_rows, rows_at, rows_usable
from . import _kernels as K
from .backends.projection import SOLVED, solve_diagonal


@jit
def _grow(backoff, scaled, predicted, step, repeated):  # type: ignore[no-untyped-def]
    """:func:`~iclsafe.filter.safety_filter._grown`, compiled (same formula, in place)."""
    largest = 0.0
    for i in range(scaled.size):
        largest = max(largest, scaled[i])
    growth_first = min(1.0, (3.0 * largest / max(step, 1e-300)) ** 2)
    for i in range(scaled.size):
        if scaled[i] > 0.0:
            missed = max(scaled[i] - predicted[i], 0.0)
            backoff[i] = max(backoff[i], missed * (1.0 if repeated[i] else growth_first))
            repeated[i] = True


@jit
def _predicted(a, c, theta_con, scale, u):  # type: ignore[no-untyped-def]
    """The previous model's scaled value at ``u``: ``(a u + theta_con + c) / scale`` per row."""
    return (mv(a, u) + theta_con + c) / scale


class Aim(NamedTuple):
    """What a step's QPs aim at and within: the ``target`` input ``(m,)``, the diagonal ``weight`` of their metric
    ``(m,)`` (cost ``1/2 (u - target)^T diag(weight) (u - target)``), the input box ``lo``, ``hi`` ``(m,)`` and the
    solver's iteration cap ``max_iter``."""

    target: np.ndarray
    weight: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    max_iter: int


@jit
def _next_input(G, b, unreachable, backoff, aim):  # type: ignore[no-untyped-def]
    """``(x, usual)``: the tightened QP's answer in the metric ``aim.weight`` (the clipped target when it meets every
    row), or ``usual = False``."""
    target, weight, lo, hi = aim.target, aim.weight, aim.lo, aim.hi
    tight, usual, nominal_ok = K.tightened(G, b, unreachable, backoff, target, lo, hi)
    if not usual:
        return target.copy(), False
    if nominal_ok:
        return np.minimum(np.maximum(target, lo), hi), True
    x, status = solve_diagonal(weight, -weight * target, G, tight, lo, hi, aim.max_iter)
    if status != SOLVED or not K.answer_holds(G, tight, x, K.FEASIBLE):
        return x, False
    return x, True


VERIFIED, LAST, STILL, NEXT, UNUSUAL = 0, 1, 2, 3, 4
"""What :func:`attempt` found at an input: every row holds there; no more builds allowed; the next answer did not
move; try ``u_next``; the usual path does not cover it (the Python loop does the step)."""


@jit
def attempt(rows, u, bound_inputs, aim, backoff, missed, previous, u_last, first, last):  # type: ignore[no-untyped-def]
    """One pass of :meth:`SafetyFilter._step`'s loop at ``u`` from the rows built there (``rows``: the
    :class:`~iclsafe.rows.compiled.RowArrays`) under ``bound_inputs`` (:class:`~iclsafe.filter._kernels.BoundInputs`)
    and ``aim`` (:class:`Aim`): ``(code, problem, worst, u_next)``, ``problem`` the
    :class:`~iclsafe.filter._kernels.Linearised` QP and ``worst`` its largest scaled excess (where the rows hold at
    ``u``, the largest excess, ``<= 0`` either way, and no QP: :func:`~iclsafe.filter._kernels.accepted`). ``previous``
    is the last
    pass's :class:`PassModel` (unread on the ``first``); ``backoff`` and ``missed`` are updated in place after a
    miss."""
    rows, bound_inputs, aim, backoff, missed, previous = borrow((rows, bound_inputs, aim, backoff, missed, previous))  # (not u: returned)
    theta_con, excess = K.exact_check(bound_inputs, rows.a, rows.phi, rows.c, u)
    if _holds(theta_con, excess):  # accepted as built: no model is needed (most steps: the nominal input)
        return VERIFIED, K.accepted(theta_con, excess), excess.max() if excess.size else -np.inf, u
    problem = K.model_rows(bound_inputs, (rows.a, rows.phi, rows.c, rows.phi_u, rows.c_u), u, aim.target, aim.lo, aim.hi, theta_con, excess)
    scale = problem.scale
    if not (math.isfinite(problem.theta_con.sum()) and math.isfinite(excess.sum())):
        return UNUSUAL, problem, np.inf, u
    scaled = excess / scale
    worst = scaled.max() if scaled.size else -np.inf
    if worst <= 0.0:
        return VERIFIED, problem, worst, u
    if not first:
        predicted = _predicted(previous.a, previous.c, previous.theta_con, previous.scale, u)
        _grow(backoff, scaled, predicted, np.linalg.norm(u - u_last), missed)
    if last:
        return LAST, problem, worst, u
    x, usual = _next_input(problem.G, problem.b, problem.unreachable, backoff, aim)
    if not usual:
        return UNUSUAL, problem, worst, u
    u_next = np.minimum(np.maximum(x, aim.lo), aim.hi)
    return (STILL if np.all(u_next == u) else NEXT), problem, worst, u_next


@inline_jit
def _holds(theta_con, excess):  # type: ignore[no-untyped-def]
    """Every row is finite and holds at the input its rows were built at (``excess <= 0``). The same test as
    ``max(excess / scale) <= 0`` below: :func:`~iclsafe.filter._kernels.scaled_rows`' ``scale`` is a finite row norm
    above its floor or 1, never 0, infinite or NaN."""
    if not (math.isfinite(theta_con.sum()) and math.isfinite(excess.sum())):
        return False
    for i in range(excess.size):
        if not excess[i] <= 0.0:
            return False
    return True


class StepOutcome(NamedTuple):
    """What a step's loop found (:func:`filter_step`, :meth:`SafetyFilter._compiled_loop`): whether it stayed on the
    ``usual`` path, whether the answer is ``verified`` (every row holds at it), how many rows were ``built`` and QPs
    ``solves``-ed, the answer ``u`` ``(m,)``, its ``rows`` (:class:`~iclsafe.rows.compiled.RowArrays`) and ``problem``
    (:class:`~iclsafe.filter._kernels.Linearised`, whose ``excess`` is each row's exact value at ``u``)."""

    usual: bool
    verified: bool
    built: int
    solves: int
    u: np.ndarray
    rows: RowArrays
    problem: K.Linearised


class WholeStep(NamedTuple):
    """:func:`whole_step`'s output: the loop's :class:`StepOutcome` and the step's rows before the input, ``h``,
    ``psi``, ``target`` ``(d,)`` and the coordinates ``y`` ``(sum k,)`` (as in :class:`~iclsafe.rows.ConstraintRows`)."""

    outcome: StepOutcome
    h: np.ndarray
    psi: np.ndarray
    y: np.ndarray
    target: np.ndarray


class PassModel(NamedTuple):
    """What :func:`attempt` needs of the last pass's :class:`~iclsafe.filter._kernels.Linearised` QP: its model rows
    ``a`` ``(d, m)`` and ``c`` ``(d,)``, the bound ``theta_con`` and the rows' ``scale`` ``(d,)``."""

    a: np.ndarray
    c: np.ndarray
    theta_con: np.ndarray
    scale: np.ndarray


@jit
def model_of(problem):  # type: ignore[no-untyped-def]
    """The :class:`PassModel` of a :class:`~iclsafe.filter._kernels.Linearised` QP."""
    return PassModel(problem.a, problem.c, problem.theta_con, problem.scale)


@jit
def no_model():  # type: ignore[no-untyped-def]
    """The :class:`PassModel` of a step's first pass (there is no last pass; :func:`attempt` does not read it)."""
    return PassModel(np.zeros((0, 0)), np.zeros(0), np.zeros(0), np.zeros(0))


@jit
def filter_step(rows_args, bound_inputs, aim, backoff, linearisations):  # type: ignore[no-untyped-def]
    """The :class:`StepOutcome` of one step (module docstring) for rows that are ``rows_at(u, rows_args)``
    (:mod:`iclsafe.rows.compiled`): the loop of :meth:`SafetyFilter._compiled_loop`, with the rows compiled too."""
    rows_args, bound_inputs, aim, backoff = borrow((rows_args, bound_inputs, aim, backoff))
    missed = np.zeros(backoff.size, dtype=np.bool_)
    u = np.minimum(np.maximum(aim.target, aim.lo), aim.hi)
    rows = rows_at(u, rows_args)
    first = linearisations > 0  # (True, not a literal: one compiled attempt for every call)
    code, problem, worst, u_next = attempt(rows, u, bound_inputs, aim, backoff, missed, no_model(), u, first, linearisations == 1)
    best_worst, best_u, best_rows, best_problem = worst, u, rows, problem
    built, solves = 1, int(code >= STILL)
    while code == NEXT:
        previous, u_last, u = model_of(problem), u, u_next
        rows = rows_at(u, rows_args)
        code, problem, worst, u_next = attempt(rows, u, bound_inputs, aim, backoff, missed, previous, u_last, built == 0,
                                               built + 1 == linearisations)
        built += 1
        solves += int(code >= STILL)
        if code != UNUSUAL and worst < best_worst:
            best_worst, best_u, best_rows, best_problem = worst, u, rows, problem
    return StepOutcome(code != UNUSUAL, code == VERIFIED, built, solves, best_u, best_rows, best_problem)


@jit
def whole_step(bound_inputs, box_lower, box_upper, diameter, prepare_args, aim, backoff, linearisations):  # type: ignore[no-untyped-def]
    """The step from the parameters the mode allows to the applied input, for rows whose whole step is compiled
    (:meth:`~iclsafe.rows.RowBuilder.step_arguments` = ``prepare_args``): the context
    (:meth:`SafetyFilter.context`), the rows before the input (:func:`~iclsafe.rows.compiled.prepare_rows`)
    and :func:`filter_step`, in one call: the :class:`WholeStep`, or ``None`` when
    the rows cannot be built for the context (:func:`~iclsafe.rows.compiled.rows_usable`: the dynamics form
    says which parameters must keep a positive lower bound; :meth:`~iclsafe.rows.RowBuilder.prepare` refuses it)."""
    bound_inputs, box_lower, box_upper, prepare_args, aim, backoff = borrow((bound_inputs, box_lower, box_upper, prepare_args, aim, backoff))
    theta_ref, deviation, deviation_norm, theta_lower = K.context(bound_inputs, box_lower, box_upper, diameter)
    if not rows_usable(prepare_args, theta_lower):
        return None
    h, psi, rows_target, y, rows_args = prepare_rows(prepare_args, theta_ref, deviation, deviation_norm, theta_lower)
    return WholeStep(filter_step(rows_args, bound_inputs, aim, backoff, linearisations), h, psi, y, rows_target)
