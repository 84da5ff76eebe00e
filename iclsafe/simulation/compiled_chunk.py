"""The closed loop's steps as compiled chunks, where every part of the loop has compiled code.

:class:`CompiledSteps` packs a :class:`~iclsafe.simulation.ClosedLoop`'s parts once per run into the named
structures of :func:`~iclsafe.simulation._chunk_kernel.advance` (``PlantArgs`` ... ``TraceArgs``), which then runs many physics steps per call with MuJoCo
called from compiled code, and unpacks what changed (the estimator's state, the filter's last input). The loop's
driver calls it between the events only Python handles (a truth change, a stop request, the chunk's end for the
sinks), and does itself each step the chunk hands back (:data:`~iclsafe.simulation._chunk_kernel.REDO` ...).

Which loops it takes (:meth:`CompiledSteps.build` says why not, otherwise): a :class:`~iclsafe.plants.MujocoPlant`;
the Euler-Lagrange form or the rigid-body form (:func:`~iclsafe.simulation._chunk_kernel.advance_rigid`) with its
kernels on; every barrier set on built-in coordinates (a site, a body,
joint positions) with built-in class-K functions, so that the filter's whole step is one compiled call (a barrier
of the user's own among them is called from it: :mod:`iclsafe.barriers.python_calls`)
(:meth:`~iclsafe.dynamics.RowBuilder.step_arguments`; MuJoCo's kinematics called from it for chains); the filter's compiled bound and its projection QP on bounded
inputs, without ``guard_changes``; :class:`~iclsafe.control.ComputedTorque` or
:class:`~iclsafe.control.TaskSpaceComputedTorque` (at a site moved by hinges); the ICL estimator with its kernels on.
The paper form (:class:`CompiledRegressorSteps`, :func:`~iclsafe.simulation._chunk_kernel.advance_regressor`): an
:class:`~iclsafe.plants.EulerPlant` and :class:`~iclsafe.dynamics.RegressorDynamics` of a model with a compiled
regressor and a constant ``g``, rows of built-in class-K functions, :class:`~iclsafe.control.FirstOrderTracking`,
the same filter (inputs with or without limits) and estimator.
Anything else runs step by step as before, with the same numbers.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from .. import mujoco_calls
from ..barriers import BodyPosition, JointPositions, SitePosition
from ..control import ComputedTorque, FirstOrderTracking, TaskSpaceComputedTorque
from ..dynamics import EulerLagrangeDynamics, RegressorDynamics, RigidBodyDynamics
from ..estimator import ICLEstimator
from ..filter import Mode, ProjectionQP, SafetyFilter
from ..plants import EulerPlant, MujocoPlant
from . import _chunk_kernel as C
from .trace import Trace



class ClosedLoopParts(Protocol):
    """What this module reads of a :class:`~iclsafe.simulation.ClosedLoop` (its parts)."""

    plant: Any
    dynamics: Any
    safety_filter: Any
    controller: Any
    estimator: Any
    row_builder: Any

MAX_CHUNK = 1000
"""Steps per compiled call at most: a stop request (Ctrl-C) is seen within this many steps."""


class CompiledSteps:
    """One run's packed arguments of :func:`~iclsafe.simulation._chunk_kernel.advance` (made by :meth:`build`)."""

    def __init__(self, loop: ClosedLoopParts, trace: Trace, truth: NDArray[np.float64], gathers: tuple[NDArray[np.int64], NDArray[np.int64]]) -> None:
        plant, dyn, filt, ctrl, est = loop.plant, loop.dynamics, loop.safety_filter, loop.controller, loop.estimator
        assert isinstance(plant, MujocoPlant) and isinstance(dyn, (EulerLagrangeDynamics, RigidBodyDynamics))
        assert isinstance(ctrl, (ComputedTorque, TaskSpaceComputedTorque))
        assert isinstance(est, ICLEstimator) and isinstance(filt, SafetyFilter) and filt._kernel is not None
        self.loop = loop
        self._bind_plant()
        nd = dyn.data
        sources = (nd.site_xpos.reshape(-1), nd.xpos.reshape(-1), nd.qpos)
        source, index = gathers
        builder = loop.row_builder
        table = builder._fused  # type: ignore[attr-defined]
        kp, kd, error_limit, limited = _joint_gains(ctrl, dyn.model.nq)
        self.nominal_args: C.NominalArgs | C.RigidNominalArgs
        self._data: C.DataArgs | C.RigidDataArgs
        if isinstance(dyn, RigidBodyDynamics):  # (its update, inverse dynamics and data: iclsafe.dynamics._body_kernels)
            self._kernel = C.advance_rigid
            self.nominal_args = C.RigidNominalArgs(
                dyn._update_arguments(), nd.qpos, nd.qvel, sources, source, index, table.ys, _servo_arguments(dyn),
            )
            fixed_inertia, implicit_dt = np.zeros((dyn.model.nv, dyn.model.nv)), 0.0  # (the Euler-Lagrange controller's; unread)
            self._data = C.RigidDataArgs(dyn._Y, np.ascontiguousarray(dyn.B, dtype=float), float(dyn.dt))
        else:
            self._kernel = C.advance
            self.nominal_args = C.NominalArgs(
                mujoco_calls.handle(dyn.model), mujoco_calls.handle(nd), nd.qpos, nd.qvel, dyn.Mbar, dyn.cbar, dyn.f_known,
                nd.qfrc_bias, nd.qfrc_passive, dyn._v, sources, source, index, table.ys, _servo_arguments(dyn),
            )
            fixed_inertia, implicit_dt = dyn.fixed_inertia, dyn.implicit * dyn.dt
            self._data = C.DataArgs(dyn._Y, dyn._hB, bool(dyn.implicit), dyn.fixed_inertia, dyn._dofs_int)
        self._control = C.ControlArgs(
            np.zeros((0, 0)), np.zeros((0, 0)), np.zeros((0, 0)), kp, kd, error_limit, limited, fixed_inertia, implicit_dt, dyn._dofs_int,
            dyn._B_pinv, np.zeros(0), False, _task_arguments(ctrl, dyn),
        )
        self._filter = _filter_arguments(loop)
        self.trace_args = _trace_arguments(trace, truth)

    def _bind_plant(self) -> None:
        """The plant's arguments, for its model and data now (a truth change gives the plant a new copy of both)."""
        plant = self.loop.plant
        assert isinstance(plant, MujocoPlant)
        self._plant_objects = (plant.model, plant.data)
        self._fields = mujoco_calls.DataFields(plant.data)
        pd = plant.data
        self.plant_args = C.PlantArgs(
            mujoco_calls.handle(plant.model), mujoco_calls.handle(pd), pd.qpos, pd.qvel, pd.ctrl, self._fields.time,
            self._fields.nefc, self._fields.warning_number, np.array(mujoco_calls.BAD_VALUE_WARNINGS, dtype=np.int64), plant._lo,
            plant._hi, float(plant.dt),
        )

    @staticmethod
    def build(loop: ClosedLoopParts, trace: Trace, truth: NDArray[np.float64]) -> tuple[CompiledSteps | CompiledRegressorSteps | None, str]:
        """``(steps, "")`` for a loop whose every part has compiled code (module docstring), else ``(None, why not)``.

        The loop must have just been reset and checked (the nominal model at the initial state)."""
        if type(loop.plant) is EulerPlant:
            return CompiledRegressorSteps.build(loop, trace, truth)
        why = _parts_refusal(loop)
        if why is not None:
            return None, why
        if loop.row_builder.step_arguments() is None:
            return None, "the barrier rows are built set by set (a class-K function or coordinate of the user's own)"
        gathers = _gathers(loop)
        if gathers is None:
            return None, "a barrier set's coordinates have no compiled gather"
        return CompiledSteps(loop, trace, truth, gathers), ""

    def advance(
        self, row: int, i: int, n: int, truth: NDArray[np.float64], fixed: NDArray[np.float64] | None,
    ) -> tuple[int, int, NDArray[np.float64], float]:
        """Up to ``n`` steps from trace row ``row`` (reference row ``i``) with the true parameters ``truth`` and the
        nominal controller's fixed parameters ``fixed`` (``None``: the estimate): ``(done, code, z, start)``
        (:func:`~iclsafe.simulation._chunk_kernel.advance`; ``start`` the plant's time before the step it ended at)."""
        loop = self.loop
        est, filt, ctrl = loop.estimator, loop.safety_filter, loop.controller
        plant = loop.plant
        if plant.model is not self._plant_objects[0] or plant.data is not self._plant_objects[1]:  # type: ignore[attr-defined]
            self._bind_plant()
        positions, velocities, accelerations = ctrl._table  # type: ignore[misc, attr-defined]
        control = self._control._replace(
            positions=positions, velocities=velocities, accelerations=accelerations,
            fixed_theta=fixed if fixed is not None else est._theta, use_fixed=fixed is not None,
        )
        filt_args = self._filter._replace(truth=filt.theta_true if filt.theta_true is not None else filt._no_truth)
        theta, scalars = est.pack()
        estimator = _estimator_arguments(est, theta, scalars)
        trace_args = self.trace_args._replace(truth=truth)
        try:
            done, code, z, u_last, start = self._kernel(
                self.plant_args, self.nominal_args, control, filt_args, estimator, self._data, trace_args, row, i, n,
            )
        except SystemError as error:  # a signal handler raised (a second stop request) while the chunk ran
            if isinstance(error.__cause__, KeyboardInterrupt):
                raise error.__cause__ from None  # (the chunk's steps are not counted: the run ends at its start)
            raise
        est.unpack(theta, scalars)
        if done or code != C.REDO:
            filt._u_prev = u_last.copy()
        return int(done), int(code), z, float(start)

    def increment_regressor(self) -> NDArray[np.float64]:
        """The ``Y_k`` of the data increment an :data:`~iclsafe.simulation._chunk_kernel.ESTIMATE` end hands back."""
        return self.loop.dynamics._Y  # type: ignore[no-any-return]


class CompiledRegressorSteps:
    """One run's packed arguments of :func:`~iclsafe.simulation._chunk_kernel.advance_regressor` (the paper form; made
    by :meth:`build`)."""

    def __init__(self, loop: ClosedLoopParts, trace: Trace, truth: NDArray[np.float64]) -> None:
        plant, dyn, filt, ctrl, est = loop.plant, loop.dynamics, loop.safety_filter, loop.controller, loop.estimator
        assert isinstance(plant, EulerPlant) and isinstance(dyn, RegressorDynamics) and isinstance(ctrl, FirstOrderTracking)
        assert isinstance(est, ICLEstimator) and isinstance(filt, SafetyFilter) and filt._kernel is not None and dyn._g_pinv is not None
        self.loop = loop
        self._nominal = C.RegressorNominalArgs(dyn.structure.compiled, dyn._x, dyn._Y, dyn._g, dyn._g_pinv, dyn._Y_k)
        self._gain = np.broadcast_to(ctrl.gain, (dyn.structure.n_states,)).astype(float).copy()
        self._filter = _filter_arguments(loop)
        self.trace_args = _trace_arguments(trace, truth)

    @staticmethod
    def build(loop: ClosedLoopParts, trace: Trace, truth: NDArray[np.float64]) -> tuple[CompiledRegressorSteps | None, str]:
        """``(steps, "")`` for a paper-form loop whose every part has compiled code (module docstring), else
        ``(None, why not)``."""
        plant, dyn, ctrl = loop.plant, loop.dynamics, loop.controller
        if type(dyn) is not RegressorDynamics:
            return None, f"the dynamics are {type(dyn).__name__}"
        checks = (
            (dyn.structure.compiled is not None, "the regressor has no compiled form (RegressorModel.compiled)"),
            (dyn.structure.constant_input, "the input matrix g(x) depends on the state"),
            (type(ctrl) is FirstOrderTracking, f"the controller is a {type(ctrl).__name__}"),
            (plant.structure is dyn.structure, "the plant and the controller's model have different structures"),
        )
        why = next((why for holds, why in checks if not holds), None) or _common_refusal(loop)
        if why is not None:
            return None, why
        if loop.row_builder.step_arguments() is None:
            return None, "the barrier rows are built set by set (a class-K function of the user's own)"
        return CompiledRegressorSteps(loop, trace, truth), ""

    def advance(
        self, row: int, i: int, n: int, truth: NDArray[np.float64], fixed: NDArray[np.float64] | None,
    ) -> tuple[int, int, NDArray[np.float64], float]:
        """:meth:`CompiledSteps.advance` for the paper form (:func:`~iclsafe.simulation._chunk_kernel.advance_regressor`):
        the plant's state and step count move by the steps taken."""
        loop = self.loop
        est, filt, ctrl, plant = loop.estimator, loop.safety_filter, loop.controller, loop.plant
        positions, velocities, _ = ctrl._table  # type: ignore[misc, attr-defined]
        control = C.TrackingArgs(positions, velocities, self._gain, fixed if fixed is not None else est._theta, fixed is not None)
        filt_args = self._filter._replace(truth=filt.theta_true if filt.theta_true is not None else filt._no_truth)
        theta, scalars = est.pack()
        estimator = _estimator_arguments(est, theta, scalars)
        x = plant._x.copy()  # type: ignore[attr-defined]
        plant_args = C.RegressorPlantArgs(x, plant._theta, plant._lo, plant._hi, float(plant.dt), int(plant._k))  # type: ignore[attr-defined]
        try:
            done, code, z, u_last, _ = C.advance_regressor(
                plant_args, self._nominal, control, filt_args, estimator, self.trace_args._replace(truth=truth), row, i, n,
            )
        except SystemError as error:  # a signal handler raised (a second stop request) while the chunk ran
            if isinstance(error.__cause__, KeyboardInterrupt):
                raise error.__cause__ from None
            raise
        est.unpack(theta, scalars)
        stepped = int(done) + int(code == C.ESTIMATE)
        plant._x = x  # type: ignore[attr-defined]
        plant._k += stepped  # type: ignore[attr-defined]
        if done or code != C.REDO:
            filt._u_prev = u_last.copy()
        return int(done), int(code), z, 0.0

    def increment_regressor(self) -> NDArray[np.float64]:
        """The ``Y_k`` of the data increment an :data:`~iclsafe.simulation._chunk_kernel.ESTIMATE` end hands back."""
        return self.loop.dynamics._Y_k  # type: ignore[no-any-return]


def _filter_arguments(loop: ClosedLoopParts) -> C.FilterArgs:
    """The filter's part of a chunk's arguments (the truth is set at each call)."""
    filt, builder = loop.safety_filter, loop.row_builder
    kind, p1, p2 = filt._kernel
    prepare_args = builder.step_arguments()
    assert prepare_args is not None
    box_lower, box_upper = filt._box
    return C.FilterArgs(
        prepare_args, filt._mode_code, kind, p1, p2, filt.needs_transport, filt._no_truth, filt._no_truth, box_lower, box_upper,
        filt._diameter, filt.input_weight, filt.u_lower, filt.u_upper, builder.n_rows, filt.linearisations,
        filt._backend.max_iter, filt.active_tolerance,
    )


def _estimator_arguments(est: ICLEstimator, theta: NDArray[np.float64], scalars: NDArray[np.float64]) -> C.EstimatorArgs:
    """The estimator's part of a chunk's arguments, around its packed ``theta`` and ``scalars`` (:meth:`ICLEstimator.pack`)."""
    return C.EstimatorArgs(
        est._A, est._c, est._Y_ring, est._z_ring, est._basis, est._decay, est._anchor, est._transport_start, theta, scalars,
        est.window_steps, est.sample_steps, est.self_check, est.data_tolerance, est._start_bound, est._theta_bar,
        est._S, est._r, est._sample_settings(),
    )


def _trace_arguments(trace: Trace, truth: NDArray[np.float64]) -> C.TraceArgs:
    """The trace's columns as a chunk writes them."""
    return C.TraceArgs(
        trace.q, trace.v, trace.points, trace.reference, trace.u_nom, trace.u, trace.h, trace.psi, trace.theta_con, trace.slack,
        trace.theta_hat, trace.theta_ub, trace.lambda_min, trace.theta_true, trace.active, trace.infeasible, truth,
    )


def _servo_arguments(dyn: EulerLagrangeDynamics | RigidBodyDynamics) -> C.ServoArgs:
    """The servos' part of the nominal model's arguments (placeholders for a model of motors only)."""
    nv, nu = dyn.model.nv, dyn.n_inputs
    K, D, c = dyn._servo if dyn._servo is not None else (np.zeros((nv, nv)), np.zeros((nv, nv)), np.zeros(nv))
    box = dyn._servo_box
    if box is None:  # (no force-limited servo: empty tables, never read)
        empty = np.zeros(0)
        limited = (np.zeros(0, dtype=np.int64), empty, np.zeros((0, 3)), empty, empty)
    else:
        limited = (box.actuators, box.gain, box.bias, box.force_lower, box.force_upper)
    data = dyn.data
    return C.ServoArgs(dyn._servo is not None, K, D, c, box is not None, *limited, data.actuator_length, data.actuator_velocity,
                       dyn.u_lower, dyn.u_upper, np.empty(nu), np.empty(nu))


def _joint_gains(ctrl: Any, nq: int) -> tuple[NDArray[np.float64], NDArray[np.float64], float, bool]:
    """``(kp, kd, error_limit, limited)`` of a :class:`ComputedTorque` (per coordinate); zeros for the task-space one."""
    if isinstance(ctrl, TaskSpaceComputedTorque):
        return np.zeros(nq), np.zeros(nq), 0.0, False
    return (
        np.broadcast_to(ctrl.kp, (nq,)).astype(float).copy(), np.broadcast_to(ctrl.kd, (nq,)).astype(float).copy(),
        float(ctrl.error_limit) if ctrl.error_limit is not None else 0.0, ctrl.error_limit is not None,
    )


def _task_arguments(ctrl: Any, dyn: EulerLagrangeDynamics | RigidBodyDynamics) -> C.TaskArgs:
    """The task part of the chunk's controller arguments (placeholders for a joint-space controller)."""
    nv = dyn.model.nv
    if not isinstance(ctrl, TaskSpaceComputedTorque):
        return C.TaskArgs(False, 0, 0, np.zeros(3), 0, 0, np.zeros(0, dtype=np.int64), np.zeros((3, nv)), np.zeros((3, nv)), 0.0, 0.0, 0.0)
    coords = ctrl.coordinates
    if ctrl._bound_to is not dyn.model:
        coords.bind(dyn.model)
        ctrl._bound_to = dyn.model
    return C.TaskArgs(
        True, mujoco_calls.handle(dyn.model), mujoco_calls.handle(dyn.data), dyn.data.site_xpos.reshape(-1), int(coords._site_id),
        int(coords._body_id), np.arange(3)[coords._rows].astype(np.int64), np.zeros((3, nv)), np.zeros((3, nv)), ctrl.kp, ctrl.kd,
        ctrl.damping,
    )


def _parts_refusal(loop: ClosedLoopParts) -> str | None:
    """Why a part of ``loop`` has no compiled step here (module docstring), or ``None``."""
    plant, dyn, filt, ctrl = loop.plant, loop.dynamics, loop.safety_filter, loop.controller
    checks = (
        (mujoco_calls.LAYOUT_PROBLEM is None, mujoco_calls.LAYOUT_PROBLEM),
        (type(plant) is MujocoPlant, f"the plant is a {type(plant).__name__}"),
        (type(dyn) in (EulerLagrangeDynamics, RigidBodyDynamics), f"the dynamics are {type(dyn).__name__}"),
        (type(ctrl) is ComputedTorque or (type(ctrl) is TaskSpaceComputedTorque and not ctrl.coordinates.affine),
         f"the controller is a {type(ctrl).__name__}"),
        (filt._range is not None, "an input has no limits"),
    )
    for holds, why in checks:
        if not holds:
            return why
    return _common_refusal(loop)


def _common_refusal(loop: ClosedLoopParts) -> str | None:
    """Why the estimator or the filter of ``loop`` has no compiled step, or a part has a method replaced; ``None`` if
    neither (both forms' chunks)."""
    plant, dyn, filt, ctrl, est = loop.plant, loop.dynamics, loop.safety_filter, loop.controller, loop.estimator
    checks = (
        (type(est) is ICLEstimator, "the estimator is not the ICL estimator"),
        (type(filt) is SafetyFilter and filt._kernel is not None and type(filt._backend) is ProjectionQP,
         "the filter has no compiled bound or QP"),
        (not (filt.guard_changes and filt.mode is not Mode.ROBUST), "the filter guards changes of the truth"),
    )
    for holds, why in checks:
        if not holds:
            return why
    for part in (plant, dyn, filt, ctrl, est, loop.row_builder):
        replaced = _replaced_method(part)
        if replaced is not None:
            return f"{type(part).__name__}.{replaced} is replaced on the instance"
    return None


def _replaced_method(part: object) -> str | None:
    """The name of a method of ``part``'s class that ``part`` replaces with an attribute of its own (a wrapper, a
    test's injection), or ``None``: the compiled step would not run it."""
    for name, value in vars(part).items():
        if callable(value) and callable(getattr(type(part), name, None)):
            return name
    return None


def _gathers(loop: ClosedLoopParts) -> tuple[NDArray[np.int64], NDArray[np.int64]] | None:
    """Where each barrier coordinate is in the nominal data: ``(source, index)`` per entry of the fused table's ``ys``,
    source 0 ``site_xpos``, 1 ``xpos``, 2 ``qpos`` (flattened); ``None`` when a set's coordinates are of another kind."""
    builder = loop.row_builder
    source: list[int] = []
    index: list[int] = []
    for plan in builder._plans:  # type: ignore[attr-defined]
        coords = plan.coordinates
        if type(coords) in (SitePosition, BodyPosition):
            rows = np.arange(3)[coords._rows]
            base = coords._site_id if type(coords) is SitePosition else coords._body_id
            source += [0 if type(coords) is SitePosition else 1] * rows.size
            index += [3 * int(base) + int(r) for r in rows]
        elif type(coords) is JointPositions:
            source += [2] * coords.dim
            index += [int(a) for a in coords._qadr]
        else:
            return None
    return np.asarray(source, dtype=np.int64), np.asarray(index, dtype=np.int64)

