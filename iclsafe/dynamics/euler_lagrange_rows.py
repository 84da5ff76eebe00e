r"""Barrier rows that are exact for the discrete step MuJoCo simulates, at the input they are built for.

Notation for one physics step (step ``dt``): ``q, v`` the measured state, ``theta = [s, d]``
(total mass, damping of the uncertain joints), and MuJoCo's Euler step
(:mod:`iclsafe.dynamics.euler_lagrange`)

.. math::  M_e(\theta)\,a = r(\theta, u) := B u + f - s\,\bar c - D(d)\,v,\qquad
           v' = v + dt\,a,\qquad q' = q + dt\,v',

with ``M_e(theta) = s Mbar + N(theta)``, ``N(theta) = N_f + I dt D(d)`` (``N_f``: armature and the
implicit part of the known damping; ``I = 1`` with implicit damping, else 0). For one barrier
``H(q) = h(y(q)) + margin`` with lifting gain ``lambda``:

**1. The discrete lifting.** ``psi = (H(q) - H(q - dt v))/dt + lambda H(q)`` (``q - dt v`` is
the previous configuration of a semi-implicit Euler step). After the step
``psi' = (H(q') - H(q))/dt + lambda H(q')``, so ``(1 + lambda dt) H(q') = H(q) + dt psi'``:
``H(q) <= 0`` and ``psi' <= T <= -H(q)/dt`` give ``H(q') <= 0``, for any barrier, curved or not,
with no curvature bound. The row asks ``psi' <= T := min(psi - dt gamma(psi), 0, -H/dt)`` (the 0 cap
where ``psi <= 0``; :func:`discrete_target`), which keeps ``psi <= 0`` and ``H <= 0`` by induction.

**2. The reference step.** Let ``theta_ref`` be where the rows are linearised
(:class:`~iclsafe.dynamics.BoundContext`), ``M_r = M_e(theta_ref)``, ``M_t = M_r / s_ref``,
``N_ref = N(theta_ref)``. For the input ``u_0`` the rows are built at, ``a_0 = M_r^{-1} r(theta_ref, u_0)``,
``q_0' = q + dt (v + dt a_0)`` and ``g = dH/dq (q_0')``; ``F_0 = ((1 + lambda dt) H(q_0') - H(q))/dt`` is
``psi'`` under ``u_0`` and ``theta_ref`` (:attr:`~iclsafe.dynamics.ConstraintRows.psi_next`).

**3. The row, multiplied by the mass.** With ``eta = a(theta, u_0) - a_0`` the true next configuration
is ``q_0' + dt^2 eta``. From ``s M_t a = r(theta, u) - Delta_N(theta) a`` (exact: ``M_e(theta) = s M_t + Delta_N(theta)``),
``Delta_N(theta) = N(theta) - (s/s_ref) N_ref = I dt D(d - d_ref) - ((s - s_ref)/s_ref) N_ref``
(it vanishes at ``theta_ref`` and is affine in ``theta``), and ``w = M_t^{-1} g``:

.. math::
    s\,(\psi' - T) = s\Big(F_0 - T - (1+\lambda dt)\,dt\,g^Ta_0\Big) + (1+\lambda dt)\,dt\,
        w^T\big(B u + f - s\bar c - D(d) v - \Delta_N(\theta) a_0\big) + E,

exactly at ``u = u_0``, where ``E = -(1+lambda dt) dt w^T Delta_N(theta) eta + s (1 + lambda dt) R_2 / dt``
and ``R_2 = H(q_0' + dt^2 eta) - H(q_0') - dt^2 g^T eta`` (the curvature of ``H`` along the gap). Every
term but ``E`` is affine in ``theta`` and in ``u``: that is the row
``a^T u + phi^T theta + c <= 0`` with ``a = (1+lambda dt) dt B^T w``,
``phi_s = F_0 - T - (1+lambda dt) dt (g^T a_0 + w^T cbar - w^T N_ref a_0 / s_ref)``,
``phi_d_j = -(1+lambda dt) dt w_j (v_j + I dt a_0_j)`` and
``c = (1+lambda dt) dt w^T (f - N_f a_0) + remainder``, ``remainder >= |E|``. (``phi`` and ``c`` move with
``u`` through ``a_0``: ``d phi_s / du = (1+lambda dt) dt (N_ref K)^T w / s_ref``, ``d phi_d_j / du =
-(1+lambda dt) I dt^2 w_j K_j`` and ``dc/du = -(1+lambda dt) dt (N_f K)^T w = -(d phi / du)^T theta_ref``,
``K = M_r^{-1} B``: at ``theta_ref`` the row's slope in ``u`` is ``a`` alone; the filter's model of the
row's bound uses both.) Since ``s > 0`` the row
holding at ``u_0`` (with the filter's bound on ``phi^T theta``) gives ``psi' <= T`` for every allowed
``theta``. At ``theta = theta_ref`` it reads ``s_ref (F_0 - T) <= 0``: for known parameters (``oracle``)
the row *is* MuJoCo's step at ``u_0``, with no remainder. Away from ``u_0`` it is the first-order model
in ``u`` (the safety filter solves with it, then builds the rows at its answer to check that exactly).

**4. The remainder** (second order in ``theta - theta_ref``, zero for known parameters). The gap
obeys ``M_e(theta) eta = -Phi (theta - theta_ref)`` with the columns ``Phi_s = cbar + Mbar a_0`` and
``Phi_d_j = (v_j + I dt a_0_j) e_j``, so ``eta = eta_1 - M_r^{-1} Delta_M eta`` with
``eta_1 = -X (theta - theta_ref)``, ``X = M_r^{-1} Phi`` and ``Delta_M = M_e(theta) - M_r``. Then

.. math::  w^T\Delta_N\eta = \underbrace{-\textstyle\sum_{j,k} (\theta-\theta_{ref})_j\,(\theta-\theta_{ref})_k\,(N_j w)^T X_k}_{\text{quadratic}}
           \;-\; (\Delta_N w)^T M_r^{-1}\Delta_M\,\eta,

``Delta_N = sum_j (theta - theta_ref)_j N_j`` (``N_s = -N_ref / s_ref``, ``N_d_j = I dt e_j e_j^T``). The
quadratic form is maximised over the box of allowed deviations ``delta`` (at its vertices, with its
diagonal clipped at 0: :func:`~iclsafe.dynamics._rows_kernels.quadratic_max`); each entry pairs one
joint's inertia with the same joint's motion, so a joint that barely moves contributes nothing. The
rest is expanded once more, ``M_r^{-1} Delta_M eta = -z_1 + M_r^{-1} Delta_M (eta - eta_1)`` with
``z_1 = M_r^{-1} Delta_M X (theta - theta_ref)``: the cubic form ``(Delta_N w)^T z_1`` is bounded entry by
entry, and the quartic rest in the norm ``||x||_M = sqrt(x^T M_r x)`` and its dual
``||x||_* = sqrt(x^T M_r^{-1} x)``: ``<= ||Delta_N w||_* eps_M^2 ||eta||_M`` with
``||M_r^{-1/2} Delta_M M_r^{-1/2}|| <= eps_M := delta_s/s_ref + I dt sum_j delta_d_j (M_r^{-1})_jj``
(``Mbar <= M_r / s_ref``, ``e_j e_j^T <= (M_r^{-1})_jj M_r``), and, with ``M_e(theta) >= mu M_r`` for every
allowed ``theta`` (``mu = lambda_min(M_r^{-1/2} M_lo M_r^{-1/2})``, ``M_lo`` the effective inertia at the
lower corner of the allowed parameters, or the cheaper ``s_lo/s_ref - I dt sum_j (d_ref_j - d_lo_j)(M_r^{-1})_jj``
when that is at least 1/2),

.. math::  \mu\|\eta\|_M^2 \le \eta^T M_e \eta = -\eta^T\Phi\Delta\theta \le \|\eta\|_M\,\|\Phi\Delta\theta\|_*,
           \qquad \|\eta\|_M \le \eta_M := \frac{1}{\mu}\Big(\delta_s\|\Phi_s\|_* + \sum_j \delta_{d_j} |\Phi_{d_j,j}|\,\|e_j\|_*\Big),

``||Delta_N w||_* <= (delta_s/s_ref) ||N_ref w||_* + I dt sum_j delta_d_j |w_j| ||e_j||_*``.
``|R_2| <= min((G_2 d_1^2 + G_1 d_2)/2, 2 G_1 d_1)`` with ``d_n`` the kinematic bounds of the barrier's coordinates
(:meth:`~iclsafe.barriers.Coordinates.kinematic_bounds`) for the joint displacements
``dt^2 |eta_j| <= dt^2 (sum_k |X_jk| delta_k + ||e_j||_* eps_M eta_M)`` and ``G_n`` the barrier's derivative
bounds over the ball of radius ``d_1`` around ``y(q_0')``. As the certificate shrinks these vanish
quadratically, so ``icl`` tends to ``oracle``.

The maths of sections 2-4 lives once, in :mod:`iclsafe.dynamics._rows_kernels`
(:func:`~iclsafe.dynamics._rows_kernels.el_prepare`, ``el_step``, ``el_assemble``); this module gathers
the kinematics (MuJoCo, on a scratch ``MjData`` of the nominal model) and the barrier values.
"""

from __future__ import annotations

import copy
import operator
from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from ..barriers import Barrier, BarrierSet, BodyPosition, CompiledBarrier, Coordinates, Cubic, JointPositions, Linear, SitePosition
from ..barriers.coordinates import PointOnChain, local_chain_bounds
from ..barriers import python_calls
from ..barriers.dispatch import KINDS
from .. import mujoco_calls
from ..exceptions import ConfigurationError, ModelError
from . import _chain_kernels as CK
from . import _rows_kernels as K
from .forms import EulerLagrangeForm
from ..rows.compiled import prepare_rows, rows_at
from ..rows import BoundContext, ConstraintRows, RowArrays, RowBuilder, StepRows, rows_from_arrays
from .vertex_rows import VertexStepRows

_BARRIER_KINDS = KINDS  # the kinds the row kernels dispatch on


def _compiled_formulas(barrier: Barrier) -> bool:
    """The rows may evaluate ``barrier`` by its compiled kernels: a :class:`CompiledBarrier` the row kernels
    dispatch on, whose Python methods are the kernels' (a subclass that overrides one in Python is not)."""
    if not isinstance(barrier, CompiledBarrier):
        return False
    cls = type(barrier)
    return cls.kind in _BARRIER_KINDS and all(
        getattr(cls, name) is getattr(CompiledBarrier, name) for name in ("value", "gradient", "derivative_bounds")
    )
_CLASS_K = {Linear: Linear.kind, Cubic: Cubic.kind}  # the class-K functions the row kernels evaluate
_COORDINATES = (SitePosition, BodyPosition, JointPositions)


def discrete_target(psi: NDArray[np.float64], gamma_psi: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
    """``psi - dt gamma(psi)``, capped at 0 where ``psi <= 0``: the most ``psi`` may be after the step.

    With ``psi <= 0`` now the cap keeps ``psi <= 0`` next (forward invariance by induction,
    whatever ``dt gamma`` is); with ``psi > 0`` (after an infeasible step) it asks for the
    decay ``dt gamma(psi)`` instead.
    """
    target = psi - dt * gamma_psi
    return np.where(psi <= 0.0, np.minimum(target, 0.0), target)


class BarrierTable:
    """One barrier set's barriers as the compiled table the row kernels read, in the set's order: a built-in one
    by its ``kind`` and compiled formulas, any other by its Python methods, which the kernels call
    (kind :data:`~iclsafe.barriers.python_calls.PYTHON`, its handle in :mod:`iclsafe.barriers.python_calls` as
    its first parameter).

    Attributes:
        barriers: The set's barriers.
        margin: The set's margin (added to every value).
        kind, params: The compiled table (``None`` with ``compiled=False``: every barrier's own
            methods are called from here, the check of the compiled formulas).
        callbacks: ``(row, barrier)`` of the barriers evaluated by their Python methods.
    """

    def __init__(self, barrier_set: BarrierSet, *, compiled: bool = True) -> None:
        self.barriers = tuple(barrier_set.barriers)
        self.margin = float(barrier_set.margin)
        k = self.barriers[0].dim
        self.kind: NDArray[np.int64] | None = None
        self.params: NDArray[np.float64] | None = None
        self.callbacks: tuple[tuple[int, Barrier], ...] = tuple(enumerate(self.barriers))
        if compiled:
            built_in = [_compiled_formulas(b) for b in self.barriers]
            self.kind = np.array([b.kind if c else python_calls.PYTHON for b, c in zip(self.barriers, built_in)], dtype=np.int64)  # type: ignore[attr-defined]
            width = max([k + 1] + [b.params.size for b, c in zip(self.barriers, built_in) if c])  # type: ignore[attr-defined]
            self.params = np.zeros((len(self.barriers), width))  # (each barrier's row, zero-padded)
            for i, (b, c) in enumerate(zip(self.barriers, built_in)):
                if c:
                    self.params[i, : b.params.size] = b.params  # type: ignore[attr-defined]
                else:
                    self.params[i, 0] = python_calls.register(b, self)
            self.callbacks = tuple((i, b) for i, (b, c) in enumerate(zip(self.barriers, built_in)) if not c)

    @property
    def compiled(self) -> bool:
        """Every barrier is built in and evaluated by the compiled formulas."""
        return self.kind is not None and not self.callbacks

    def values(self, y: NDArray[np.float64], out: NDArray[np.float64]) -> None:
        """``h_i(y) + margin`` into ``out``."""
        if self.kind is None:
            for i, b in self.callbacks:
                out[i] = float(b.value(y)) + self.margin
            return
        K.set_values(self.kind, self.params, np.ascontiguousarray(y), self.margin, out)
        python_calls.raise_pending()

    def linearisation(self, y: NDArray[np.float64], J: NDArray[np.float64], value: NDArray[np.float64], grad_q: NDArray[np.float64]) -> None:
        """``h_i(y) + margin`` into ``value`` and ``J^T dh_i/dy`` into the rows of ``grad_q``."""
        if self.kind is None:
            for i, b in self.callbacks:
                value[i] = float(b.value(y)) + self.margin
                grad_q[i] = np.asarray(b.gradient(y), dtype=float) @ J
            return
        K.set_linearisation(self.kind, self.params, np.ascontiguousarray(y), np.ascontiguousarray(J), self.margin, value, grad_q)
        python_calls.raise_pending()

    def curvature(self, y: NDArray[np.float64], d1: float, d2: float, out: NDArray[np.float64]) -> None:
        """``min((G2 d1^2 + G1 d2)/2, 2 G1 d1)`` per barrier into ``out`` (see :func:`~iclsafe.dynamics._rows_kernels.set_curvature`)."""
        if self.kind is None:
            for i, b in self.callbacks:
                g1, g2, _ = b.derivative_bounds(y, d1)
                out[i] = K.curvature_bound(float(g1), float(g2), float(d1), float(d2))
            return
        K.set_curvature(self.kind, self.params, np.ascontiguousarray(y), float(d1), float(d2), out)
        python_calls.raise_pending()


class _SetPlan:
    """One barrier set: its coordinates, barrier table, rows and class-K description."""

    def __init__(self, barrier_set: BarrierSet, start: int, nv: int, *, compiled: bool) -> None:
        coords = barrier_set.coordinates
        assert coords is not None
        self.coordinates: Coordinates = coords
        self.table = BarrierTable(barrier_set, compiled=compiled)
        self.rows = slice(start, start + len(barrier_set))
        self.chain = not coords.affine
        self.lift = float(barrier_set.lift_gain)
        self.gamma = barrier_set.gamma
        # the compiled kinematic bound: a chain of hinges has a reach bound valid at every configuration
        self.reach = getattr(coords, "reach_bound", None) if isinstance(coords, PointOnChain) else None
        chain = isinstance(coords, PointOnChain)
        self.hinge_mask = coords.hinge_mask if chain else np.zeros(nv, dtype=np.bool_)  # type: ignore[attr-defined]
        self.slide_mask = coords.slide_mask if chain else np.zeros(nv, dtype=np.bool_)  # type: ignore[attr-defined]


class EulerLagrangeRowBuilder(RowBuilder):
    """Discrete-step rows of barrier sets on a MuJoCo model (module docstring for the derivation).

    Args:
        dynamics: The model (its :meth:`~EulerLagrangeDynamics.update` is called by the loop).
        barrier_sets: The safe set; every set needs coordinates.
        compiled: Evaluate built-in barriers with the compiled formulas (``False``: through the
            barriers' Python methods, the check of those formulas).

    Raises:
        ConfigurationError: A set has no coordinates.
        ModelError: A coordinate names a site, body or joint the model does not have.
    """

    def __init__(self, dynamics: EulerLagrangeForm, barrier_sets: Sequence[BarrierSet], *, compiled: bool = True) -> None:
        model = dynamics.model
        if not np.array_equal(model.jnt_qposadr, model.jnt_dofadr):
            raise ModelError("the rows need hinge and slide joints only (one position per velocity)")
        plans = []
        start = 0
        for bset in barrier_sets:
            if bset.coordinates is None:
                raise ConfigurationError(
                    f"barrier set {list(bset.names)} has no coordinates; a MuJoCo model needs e.g. "
                    "SitePosition('site', 'xy') or JointPositions([...])"
                )
            bset.coordinates.bind(model)
            plans.append(_SetPlan(bset, start, model.nv, compiled=compiled))
            start += len(bset)
        self.dynamics = dynamics
        self.barrier_sets = tuple(barrier_sets)
        self._plans = plans
        self.names = tuple(n for s in barrier_sets for n in s.names)
        self.uncertified = tuple(b.name for s in barrier_sets for b in s.barriers if not b.linear and not b.certified)
        self.scratch = mujoco.MjData(model)  # kinematics at the configurations the rows look at
        self._chains = any(p.chain for p in plans)
        n = self.n_rows
        self._lift = np.array([p.lift for p in plans for _ in range(len(p.table.barriers))])
        self._gamma_kind = np.zeros(n, dtype=np.int64)
        self._gamma_gain = np.zeros(n)
        self._gamma_python = False
        for p in plans:
            if type(p.gamma) in _CLASS_K:
                self._gamma_kind[p.rows] = _CLASS_K[type(p.gamma)]
                self._gamma_gain[p.rows] = p.gamma.gain  # type: ignore[attr-defined]
            else:
                self._gamma_python = True

        self._fused = self._fused_table() if compiled else None
        self._step_arguments: tuple[tuple[Any, ...], tuple[Any, ...]] | None = None  # (the dynamics' arrays, step_arguments())

    def _fused_table(self) -> "_FusedTable | None":
        """The tables of :func:`~iclsafe.dynamics._rows_kernels.all_rows` when every class-K function and coordinate
        is built in and every chain has a reach bound (else ``None``: one set at a time). Barriers of the user's
        own are evaluated by their Python methods, which the kernels call (:class:`BarrierTable`)."""
        plans = self._plans
        if self._gamma_python or any(p.table.kind is None for p in plans) or not all(type(p.coordinates) in _COORDINATES for p in plans):
            return None
        if any(p.chain and p.reach is None for p in plans):
            return None
        return _FusedTable(plans, self.dynamics.model.nv)

    @property
    def compiled(self) -> bool:
        """Every barrier is evaluated by the compiled formulas (the row assembly always is)."""
        return all(p.table.compiled for p in self._plans)

    def prepare(self, context: BoundContext) -> "EulerLagrangeStepRows":
        """The rows of the state at the last ``update`` for ``context`` (module docstring, sections 1-2)."""
        s_lo = float(context.theta_lower[0])
        if not s_lo > 0.0:
            raise ConfigurationError(
                f"the mass must stay positive over the parameters the filter allows; got a lower bound {s_lo!r} (use a Box Theta with mass > 0)"
            )
        if self._fused is not None:
            return _FusedStepRows(self, context)
        return EulerLagrangeStepRows(self, context)

    def box_rows(self, context: BoundContext, level: int = 0) -> StepRows | None:
        """The rows over the context's box from the vertices of its damping box (:mod:`~iclsafe.dynamics.vertex_rows`),
        level 0 only; ``None`` where they add nothing (known parameters, no uncertain damping that deviates) and above.

        (Level 1, the pieces of missed barriers cut where the rows are built, is sound but not used here: on gen3,
        robust, 30 s, it ended at a joint limit at 5.9 s after 248 infeasible steps, where level 0 alone completes with
        145: the filter's other answers led the armature-free arm elsewhere.)"""
        if context.known or not bool((np.asarray(context.deviation)[1:] > 0.0).any()) or level != 0:
            return None
        return VertexStepRows(self.prepare(context), context)  # a fused step's rows: the vertex sums compiled

    def row_scale(self, theta: NDArray[np.float64]) -> float:
        """What a row is ``psi' - target`` times at ``theta`` (at most): the total mass ``s = theta[0]`` (these rows bound
        ``s (psi' - T)``, module docstring)."""
        return float(theta[0])

    def fill_coordinates(self) -> None:
        """Every set's coordinates and Jacobians at the last update into the fused table's ``ys``, ``Js``."""
        table, dyn = self._fused, self.dynamics
        assert table is not None
        for plan, sl in zip(self._plans, table.slices):
            y, J, _ = dyn.kinematics(plan.coordinates)
            table.ys[sl] = y
            table.Js[sl] = J

    def input_box(self) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """The dynamics' state-dependent box (:meth:`EulerLagrangeDynamics.input_box`), if it has one."""
        box = getattr(self.dynamics, "input_box", None)
        return box() if box is not None else None

    def step_arguments(self) -> tuple[Any, ...] | None:
        """:func:`~iclsafe.rows.compiled.prepare_rows`' arguments before ``theta_ref`` for the state at the
        last update (:meth:`RowBuilder.step_arguments`): when the sets are fused (barriers of the user's own
        included: the kernels call their Python methods); else ``None``. With chains the last one is the kinematics'
        (``kin``), and MuJoCo is called from compiled code."""
        return self._fused_arguments() if self._fused is not None else None

    def _fused_arguments(self) -> tuple[Any, ...]:
        """:meth:`step_arguments` of a builder whose sets are fused (what :class:`_FusedStepRows` builds from)."""
        table, dyn = self._fused, self.dynamics
        assert table is not None
        self.fill_coordinates()
        # every array here is the dynamics' or the table's own, filled in place at each update: the tuple is made
        # again only when one of the dynamics' arrays was replaced
        state = (dyn.Mbar, dyn.cbar, dyn.f_known, dyn.configuration, dyn.velocity, dyn.B, dyn.fixed_inertia, dyn.uncertain_dofs, dyn.implicit, dyn.dt)
        cached = self._step_arguments
        if cached is None or not all(map(operator.is_, state, cached[0])):
            Mbar, cbar, f_known, q, v, B, fixed_inertia, dofs, implicit, dt = state
            model = K.StepModel(Mbar, cbar, f_known, q, v, B, fixed_inertia, dofs, implicit, dt)
            buffers = table.buffers()
            affine = K.RowsPrepare(self.row_table(), buffers, model)
            arguments: K.RowsPrepare | CK.ChainPrepare = CK.ChainPrepare(affine, self._kinematics_arguments()) if self._chains else affine
            self._step_arguments = cached = state, arguments
        return cached[1]

    def row_table(self) -> K.RowTable:
        """The fused table's barriers with this builder's lifting gains and class-K functions, as the kernels read them."""
        table = self._fused
        assert table is not None
        return K.RowTable(table.kind, table.params, table.set_table, table.hinge_masks, table.slide_masks, self._lift, self._gamma_kind,
                          self._gamma_gain)

    def _kinematics_arguments(self) -> tuple[Any, ...]:
        """``kin`` of :func:`~iclsafe.dynamics._chain_kernels.chain_prepare`: what its compiled MuJoCo calls need."""
        dyn, table, scratch = self.dynamics, self._fused, self.scratch
        assert table is not None
        chains = []
        for s, (plan, sl) in enumerate(zip(self._plans, table.slices)):
            if plan.chain:
                coords = plan.coordinates
                assert isinstance(coords, (SitePosition, BodyPosition))
                axes = np.arange(3)[coords._rows]
                kind, index = (0, coords._site_id) if isinstance(coords, SitePosition) else (1, coords._body_id)
                chains.append([s, kind, int(index), sl.start, axes.size, *axes.tolist(), *([-1] * (3 - axes.size))])
        def sources(data: mujoco.MjData) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
            return data.site_xpos.reshape(-1), data.xpos.reshape(-1)

        return (
            mujoco_calls.handle(dyn.model), mujoco_calls.handle(dyn.data), sources(dyn.data), mujoco_calls.handle(scratch), scratch.qpos,
            sources(scratch), np.array(chains, dtype=np.int64).reshape(-1, 8), np.zeros((3, dyn.model.nv)),
        )

    def targets(self, psi: NDArray[np.float64], h: NDArray[np.float64]) -> NDArray[np.float64]:
        """The target of every row for ``psi`` and ``h`` now (module docstring, section 1)."""
        dt = self.dynamics.dt
        out = np.empty(psi.size)
        if self._gamma_python:
            for p in self._plans:
                t = discrete_target(psi[p.rows], np.asarray(p.gamma(psi[p.rows]), dtype=float), dt)
                with np.errstate(invalid="ignore"):
                    out[p.rows] = np.minimum(t, -h[p.rows] / dt)
            return out
        K.discrete_targets(psi, h, self._gamma_kind, self._gamma_gain, dt, True, out)
        return out


class _FusedTable:
    """Every set's barriers and coordinates as the tables of :func:`~iclsafe.dynamics._rows_kernels.all_rows`, and its buffers."""

    def __init__(self, plans: Sequence[_SetPlan], nv: int) -> None:
        n = sum(len(p.table.barriers) for p in plans)
        width = max(p.table.params.shape[1] for p in plans if p.table.params is not None)
        self.kind = np.zeros(n, dtype=np.int64)
        self.params = np.zeros((n, width))
        self.set_table = np.zeros((len(plans), 7))
        self.hinge_masks = np.zeros((len(plans), nv), dtype=np.bool_)
        self.slide_masks = np.zeros((len(plans), nv), dtype=np.bool_)
        self.slices = []
        y = 0
        for s, p in enumerate(plans):
            k = p.table.barriers[0].dim
            assert p.table.kind is not None and p.table.params is not None
            self.kind[p.rows] = p.table.kind
            self.params[p.rows, : p.table.params.shape[1]] = p.table.params
            self.set_table[s] = (p.rows.start, p.rows.stop, y, k, p.table.margin, 1.0 if p.chain else 0.0, p.reach or 0.0)
            self.hinge_masks[s], self.slide_masks[s] = p.hinge_mask, p.slide_mask
            self.slices.append(slice(y, y + k))
            y += k
        self.ys = np.zeros(y)
        self.Js = np.zeros((y, nv))
        self.ys_prev = np.zeros(y)
        self.ys1 = np.zeros(y)
        self.Js1 = np.zeros((y, nv))
        self.n_rows, self.nv = n, nv
        self._buffers = K.Coordinates(self.ys, self.Js, self.ys_prev, self.ys1, self.Js1)

    def buffers(self) -> K.Coordinates:
        """The table's coordinate buffers (filled in place at each update), as the kernels read them."""
        return self._buffers


class EulerLagrangeStepRows(StepRows):
    """The rows of one step of an :class:`EulerLagrangeRowBuilder`, as functions of the input."""

    def __init__(self, builder: EulerLagrangeRowBuilder, context: BoundContext) -> None:
        dyn = builder.dynamics
        self.builder = builder
        self.context = context
        self.known = context.known
        dt = dyn.dt
        self.dofs = dyn.uncertain_dofs
        self._barrier_state()
        n = builder.n_rows
        self._model = K.StepModel(dyn.Mbar, dyn.cbar, dyn.f_known, self.q, self.v, dyn.B, dyn.fixed_inertia, self.dofs, dyn.implicit, dt)
        self._ref = K.el_prepare(self._model, context.theta_ref, context.deviation, context.theta_lower)
        self._h1 = np.empty(n)
        self._grad1 = np.empty((n, dyn.model.nv))
        self._curvature = np.zeros(n)

    def with_context(self, context: BoundContext) -> "EulerLagrangeStepRows":
        """The same state's rows for another ``context`` (the barrier values now are shared, not recomputed)."""
        other = copy.copy(self)
        other.context, other.known = context, context.known
        other._ref = K.el_prepare(self._model, context.theta_ref, context.deviation, context.theta_lower)
        other._h1, other._grad1, other._curvature = np.empty_like(self._h1), np.empty_like(self._grad1), np.zeros_like(self._curvature)
        return other

    def _barrier_state(self) -> None:
        """``q``, ``v``, ``h``, ``psi``, ``target``, ``crossing`` and ``y`` of the state at the last update (module docstring, section 1),
        and each set's coordinates and Jacobian there (``_ys``, ``_Js``)."""
        builder, dyn = self.builder, self.builder.dynamics
        dt = dyn.dt
        model, scratch = dyn.model, builder.scratch
        self.q = dyn.configuration.copy()
        self.v = dyn.velocity.copy()
        n = builder.n_rows
        h = np.empty(n)
        h_prev = np.empty(n)
        points = []
        self._Js: list[NDArray[np.float64]] = []
        for plan in builder._plans:
            y, J, _ = dyn.kinematics(plan.coordinates)
            points.append(y)
            self._Js.append(J)
            plan.table.values(y, h[plan.rows])
            if not plan.chain:  # affine: y(q - dt v) = y - dt J v exactly
                plan.table.values(y - dt * (J @ self.v), h_prev[plan.rows])
        if builder._chains:
            scratch.qpos[:] = self.q - dt * self.v  # the previous configuration of the Euler step
            mujoco.mj_kinematics(model, scratch)
            for plan in builder._plans:
                if plan.chain:
                    plan.table.values(plan.coordinates.position(model, scratch), h_prev[plan.rows])
        self.h = h
        self.psi = (h - h_prev) / dt + builder._lift * h
        self.target = builder.targets(self.psi, h)
        with np.errstate(invalid="ignore"):
            self.crossing = -h / dt
        self._ys = [y.copy() for y in points]
        self.y = np.concatenate(self._ys)

    def barriers_at(
        self, q1: NDArray[np.float64], delta: NDArray[np.float64], *, local: bool = False,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``(H(q1), dH/dq(q1), |R_2| bound)`` per row at the next configuration ``q1``, the curvature bound for joint
        displacements of at most ``delta`` (zero for known parameters); buffers of this object, valid until the next call."""
        builder, model, scratch = self.builder, self.builder.dynamics.model, self.builder.scratch
        h1, grad1, curvature = self._h1, self._grad1, self._curvature
        if builder._chains:
            scratch.qpos[:] = q1
            mujoco.mj_kinematics(model, scratch)
            mujoco.mj_comPos(model, scratch)
        for plan, y0, J0 in zip(builder._plans, self._ys, self._Js):
            rows = plan.rows
            if plan.chain:
                y1, J1 = plan.coordinates.position_jacobian(model, scratch)
            else:  # affine: exact
                y1, J1 = y0 + J0 @ (q1 - self.q), J0
            plan.table.linearisation(y1, J1, h1[rows], grad1[rows])
            if not self.known:
                if plan.chain:
                    if plan.reach is not None and local:
                        d1, d2 = local_chain_bounds(
                            plan.coordinates.point_jacobian(), float(plan.reach), plan.hinge_mask, plan.slide_mask, delta,  # type: ignore[attr-defined]
                        )
                    elif plan.reach is not None:
                        d1, d2, _ = K.chain_bounds(float(plan.reach), plan.hinge_mask, plan.slide_mask, delta, True)
                    else:
                        d1, d2, _ = plan.coordinates.kinematic_bounds(model, scratch, delta)
                else:
                    d1, d2 = K.affine_bound(np.ascontiguousarray(J1), delta), 0.0
                plan.table.curvature(y1, d1, d2, curvature[rows])
        return h1, grad1, curvature

    def at(self, u: NDArray[np.float64]) -> ConstraintRows:
        """The rows linearised at ``u`` (module docstring, sections 2-4)."""
        return self.at_with_reach(u)[0]

    def at_with_reach(self, u: NDArray[np.float64]) -> tuple[ConstraintRows, NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`at`, with where the step can end: ``(rows, q_1, delta)``, ``q_1`` the next configuration under ``u`` at
        ``theta_ref`` and ``delta`` the per-joint bound on how far the true one is from it over the context's parameters
        (shape ``(nv,)`` each; :func:`~iclsafe.dynamics._rows_kernels.el_step`)."""
        u = np.ascontiguousarray(u, dtype=float)
        reach = K.el_step(u, self._model, self._ref)
        q1, delta = reach.q1, reach.delta
        h1, grad1, curvature = self.barriers_at(q1, delta)
        arrays = K.el_assemble(u, self._model, self._ref, reach, self.h, self.target, h1, grad1, curvature, self.builder._lift)
        return rows_from_arrays(u, arrays, self.h, self.psi, self.y, self.target), q1, delta


class _FusedStepRows(EulerLagrangeStepRows):
    """:class:`EulerLagrangeStepRows` with every set at once: the step before the input and the rows at each input
    are one compiled call each (:func:`~iclsafe.rows.compiled.prepare_rows`, :func:`~iclsafe.rows.compiled.rows_at`
    over :meth:`EulerLagrangeRowBuilder.step_arguments`), for builders whose sets are fused."""

    def __init__(self, builder: EulerLagrangeRowBuilder, context: BoundContext) -> None:
        dyn = builder.dynamics
        table = builder._fused
        assert table is not None
        arguments = builder._fused_arguments()
        self.builder, self.context, self.table = builder, context, table
        self.known = context.known
        self.dofs = dyn.uncertain_dofs
        self.h, self.psi, self.target, self.ys, self.compiled_rows = prepare_rows(  # (copies q, v, ys, Js)
            arguments, context.theta_ref, context.deviation, context.deviation_norm, context.theta_lower,
        )
        python_calls.raise_pending()
        self.y = self.ys
        with np.errstate(invalid="ignore"):
            self.crossing = -self.h / dyn.dt

    has_arrays = True

    def at(self, u: NDArray[np.float64]) -> ConstraintRows:
        u = np.ascontiguousarray(u, dtype=float)
        return self.from_compiled(u, self.arrays_at(u))

    def arrays_at(self, u: NDArray[np.float64]) -> RowArrays:
        arrays = rows_at(u, self.compiled_rows)
        python_calls.raise_pending()
        return arrays

    def from_compiled(self, u: NDArray[np.float64], out: RowArrays) -> ConstraintRows:
        return rows_from_arrays(u, out, self.h, self.psi, self.y, self.target)
