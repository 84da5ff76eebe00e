r"""Barrier rows for the paper form, exact for its explicit Euler step at the input they are built for.

The plant steps ``x' = x + dt (Y(x, t) theta + g(x) u)`` (relative degree 1). For one barrier
``B(x) = h(x) + margin``:

**Invariance.** Enforce ``B(x') <= T := min(B - dt gamma(B), 0)`` (the cap keeps ``B <= 0`` by
induction whatever ``dt gamma`` is; for ``B > 0`` after an infeasible step, only the decay is
asked). In the continuous limit this is eq. 12, ``dB^T xdot <= -gamma(B)``.

**The row at an input** ``u_0``. With ``x_0' = x + dt (Y theta_ref + g u_0)`` (the step at the
reference parameters of the :class:`~iclsafe.dynamics.BoundContext`) and ``b = dB/dx (x_0')``, the
true next state is ``x_0' + dt Y (theta - theta_ref)``, so, exactly at ``u = u_0``,

.. math::  B(x') = B(x_0') + dt\,b^T Y(\theta - \theta_{ref}) + R_2,\qquad
           |R_2| \le \tfrac12 G_2\,dt^2 E^2,

``E >= ||Y (theta - theta_ref)||`` over the allowed parameters (``min(sum_j ||Y_j|| delta_j, ||Y||_F delta)``)
and ``G_2`` the barrier's Hessian bound over the ball of radius ``dt E`` around ``x_0'``. Divided by
``dt``, ``B(x') <= T`` is the row ``a^T u + phi^T theta + c <= 0`` with ``a = g^T b``, ``phi = Y^T b``
(eq. 16's ``dB^T g`` and ``Y^T dB``, taken at ``x_0'``) and
``c = (B(x_0') - T + G_2 dt^2 E^2 / 2)/dt - a^T u_0 - phi^T theta_ref``: exact at ``u_0`` for known
parameters, the first-order model in ``u`` elsewhere (the filter checks its answer by building the
rows there). The assembly is :func:`iclsafe.dynamics._rows_kernels.regressor_assemble`.

**Compiled.** Where every class-K function is built in (``Linear``, ``Cubic``) the builder's sets are one table and a
step's rows are the compiled kernels of :mod:`iclsafe.dynamics._regressor_kernels` (barriers of the user's own
among them are called back from there), registered with the compiled row contract
(:meth:`RegressorRowBuilder.step_arguments`): the filter's one-call step builds them without Python. Otherwise the
sets' barrier tables are called one by one from :class:`RegressorStepRows`, through the same kernels for the
reference step and the parameters' spread.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..barriers import BarrierSet
from ..exceptions import ConfigurationError
from ..barriers import python_calls
from . import _regressor_kernels as RK
from ._dynamics_kernels import euler_step
from . import _rows_kernels as K
from .euler_lagrange_rows import _CLASS_K, BarrierTable, discrete_target
from .forms import RegressorForm
from ..rows import BoundContext, ConstraintRows, RowArrays, RowBuilder, StepRows, rows_from_arrays
from ..rows.compiled import prepare_rows, rows_at



class RegressorRowBuilder(RowBuilder):
    """Rows of barrier sets written in the paper-form state (module docstring for the derivation).

    Raises:
        ConfigurationError: A set has coordinates (the paper form writes barriers in ``x``)
            or the wrong dimension.
    """

    def __init__(self, dynamics: RegressorForm, barrier_sets: Sequence[BarrierSet], *, compiled: bool = True) -> None:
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
        self._tables = [BarrierTable(s, compiled=compiled) for s in barrier_sets]
        bounds = np.cumsum([0] + [len(s) for s in barrier_sets])
        self._slices = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])]
        n = self.n_rows
        self._gamma_kind = np.zeros(n, dtype=np.int64)
        self._gamma_gain = np.zeros(n)
        self._gamma_python = any(type(s.gamma) not in _CLASS_K for s in barrier_sets)
        for s, rows in zip(barrier_sets, self._slices):
            if type(s.gamma) in _CLASS_K:
                self._gamma_kind[rows] = _CLASS_K[type(s.gamma)]
                self._gamma_gain[rows] = s.gamma.gain  # type: ignore[attr-defined]
        self._table = self._row_table() if compiled and not self._gamma_python else None
        self._step_arguments: tuple[tuple[Any, ...], RK.RegressorPrepare] | None = None  # (the dynamics' arrays, step_arguments())

    def _row_table(self) -> K.RowTable:
        """Every set's barriers and class-K functions as one table (module docstring, "Compiled")."""
        n, k = self.n_rows, self.dynamics.structure.n_states
        width = max(t.params.shape[1] for t in self._tables if t.params is not None)
        kind = np.zeros(n, dtype=np.int64)
        params = np.zeros((n, width))
        set_table = np.zeros((len(self._tables), 7))
        for s, (table, rows) in enumerate(zip(self._tables, self._slices)):
            assert table.kind is not None and table.params is not None
            kind[rows] = table.kind
            params[rows, : table.params.shape[1]] = table.params
            set_table[s] = (rows.start, rows.stop, 0, k, table.margin, 0.0, 0.0)
        no_chain = np.zeros((len(self._tables), k), dtype=np.bool_)
        return K.RowTable(kind, params, set_table, no_chain, no_chain.copy(), np.zeros(n), self._gamma_kind, self._gamma_gain)

    def step_arguments(self) -> RK.RegressorPrepare | None:
        """:func:`~iclsafe.rows.compiled.prepare_rows`' arguments before ``theta_ref`` for the state at the last update
        (:meth:`RowBuilder.step_arguments`), when the sets are one table; else ``None``. The state's arrays are the
        dynamics' own, filled in place at each update: the tuple is made again only when one of them was replaced."""
        if self._table is None:
            return None
        dyn = self.dynamics
        state = (dyn.state, dyn.regressor, dyn.input_matrix)
        cached = self._step_arguments
        if cached is None or not all(a is b for a, b in zip(state, cached[0])):
            x, Y, g = (np.ascontiguousarray(a, dtype=float) for a in state)
            arguments = RK.RegressorPrepare(self._table, RK.RegressorState(x, Y, g, float(dyn.dt)))
            if not (x is state[0] and Y is state[1] and g is state[2]):
                return arguments  # (the dynamics' arrays are not C-contiguous doubles: copies, made each step)
            self._step_arguments = cached = state, arguments
        return cached[1]

    @property
    def compiled(self) -> bool:
        """Every barrier is evaluated by the compiled formulas (the row assembly always is)."""
        return all(t.compiled for t in self._tables)

    def prepare(self, context: BoundContext) -> StepRows:
        arguments = self.step_arguments()
        if arguments is not None:
            return _CompiledRegressorStepRows(self, context, arguments)
        return RegressorStepRows(self, context)

    def targets(self, psi: NDArray[np.float64]) -> NDArray[np.float64]:
        """``min(B - dt gamma(B), 0)`` (no cap where ``B > 0``) per row."""
        dt = self.dynamics.dt
        out = np.empty(psi.size)
        if self._gamma_python:
            for s, rows in zip(self.barrier_sets, self._slices):
                out[rows] = discrete_target(psi[rows], np.asarray(s.gamma(psi[rows]), dtype=float), dt)
            return out
        K.discrete_targets(psi, psi, self._gamma_kind, self._gamma_gain, dt, False, out)
        return out


class RegressorStepRows(StepRows):
    """The rows of one step of a :class:`RegressorRowBuilder`, as functions of the input, set by set (a class-K
    function of the user's own among the sets)."""

    def __init__(self, builder: RegressorRowBuilder, context: BoundContext) -> None:
        dyn = builder.dynamics
        self.builder = builder
        self.context = context
        self.x = np.array(dyn.state, dtype=float)
        self.Y = np.array(dyn.regressor, dtype=float)
        self.g = np.array(dyn.input_matrix, dtype=float)
        n = builder.n_rows
        h = np.empty(n)
        for table, rows in zip(builder._tables, builder._slices):
            table.values(self.x, h[rows])
        self.h = h
        self.psi = h
        self.target = builder.targets(h)
        # E >= ||Y (theta - theta_ref)|| for every allowed theta
        self.spread = 0.0 if context.known else float(RK.regressor_spread(self.Y, context.deviation, float(context.deviation_norm)))
        self._h1 = np.empty(n)
        self._grad1 = np.empty((n, self.x.size))
        self._curvature = np.zeros(n)
        self._eye = np.eye(self.x.size)

    def at(self, u: NDArray[np.float64]) -> ConstraintRows:
        dt = self.builder.dynamics.dt
        ctx = self.context
        u = np.ascontiguousarray(u, dtype=float)
        x1 = euler_step(self.x, self.Y, self.g, ctx.theta_ref, u, dt)
        h1, grad1, curvature = self._h1, self._grad1, self._curvature
        for table, rows in zip(self.builder._tables, self.builder._slices):
            table.linearisation(x1, self._eye, h1[rows], grad1[rows])
            if self.spread > 0.0:
                table.curvature(x1, dt * self.spread, 0.0, curvature[rows])
        a, phi, c, psi_next = K.regressor_assemble(u, self.h, self.target, h1, grad1, curvature, self.Y, self.g, ctx.theta_ref, dt)
        remainder = curvature / dt
        return ConstraintRows(
            a=a, phi=phi, c=c, h=self.h, psi=self.psi, y=self.x, target=self.target, remainder=remainder, psi_next=psi_next, u_lin=u,
        )


class _CompiledRegressorStepRows(StepRows):
    """The rows of one step of a :class:`RegressorRowBuilder` whose sets are one table: the step before the input and
    the rows at each input are one compiled call each (:func:`~iclsafe.rows.compiled.prepare_rows`,
    :func:`~iclsafe.rows.compiled.rows_at` over :meth:`RegressorRowBuilder.step_arguments`), the numbers of the filter's
    one-call step."""

    has_arrays = True

    def __init__(self, builder: RegressorRowBuilder, context: BoundContext, arguments: RK.RegressorPrepare) -> None:
        self.builder, self.context = builder, context
        self.h, self.psi, self.target, self.y, self._at = prepare_rows(
            arguments, context.theta_ref, context.deviation, float(context.deviation_norm), context.theta_lower,
        )
        python_calls.raise_pending()
        self.x = self.y

    def at(self, u: NDArray[np.float64]) -> ConstraintRows:
        u = np.ascontiguousarray(u, dtype=float)
        return self.from_compiled(u, self.arrays_at(u))

    def arrays_at(self, u: NDArray[np.float64]) -> RowArrays:
        arrays = rows_at(u, self._at)
        python_calls.raise_pending()
        return arrays

    def from_compiled(self, u: NDArray[np.float64], out: RowArrays) -> ConstraintRows:
        return rows_from_arrays(u, out, self.h, self.psi, self.y, self.target)
