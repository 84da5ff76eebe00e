"""Many physics steps of :meth:`~iclsafe.simulation.ClosedLoop._step` in one compiled call (:func:`advance`).

Where every part of the loop has compiled code (see :mod:`iclsafe.simulation.compiled_chunk` for which), one call
runs up to ``n`` steps of the closed loop with no Python between them, in the order of ``ClosedLoop._step``:

1. the nominal model at the measured state (``mj_fwdPosition``, ``mj_fwdVelocity``, ``mj_fullM``, called from
   compiled code: :mod:`iclsafe.mujoco_calls`) and the barrier coordinates there;
2. the nominal input (computed torque, in joints or at a site, on the controller's reference table);
3. the filter's whole step (:func:`~iclsafe.filter._step_kernel.whole_step`: context, rows, bound, QP, check);
4. the plant's step (``mj_step``) and its checks;
5. the ICL data increment and the estimator's step (self-check, update, certificate, counters, and the sample when
   a window closes on the sampling grid);
6. the trace row.

Each function it calls is the one the per-step path calls, with the same arguments, so a step done here gives
bitwise the numbers of the same step done there (``tests/test_compiled_chunk.py`` compares whole runs). What the
usual path does not cover ends the call early with a code that says where (:data:`REDO`, :data:`PLANT`,
:data:`ESTIMATE`), and Python does the rest of that step with the per-step code.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .._borrow import borrow
from .._jit import inline_jit, jit
from ..control.task_space import task_space_command
from ..dynamics._dynamics_kernels import (
    euler_step, icl_increment, inverse_dynamics, regressor_increment, regressor_inverse, servo_box, servo_force, squared_norm,
)
from ..dynamics._body_kernels import RigidUpdate, rigid_increment, rigid_inverse_dynamics, rigid_update
from ..dynamics.compiled_regressor import regressor_into
from ..estimator._kernels import (
    CONTRACTION, FLOOR, FLOOR_INCREMENT, LAMBDA_MIN, PHI_NORM, SINCE_SAMPLE, STEPS_TOTAL, THETA_UB, UPDATES, SampleSettings,
)
from ..estimator._kernels import advance as estimator_advance
from ..estimator._kernels import check as estimator_check
from ..estimator._kernels import sample as estimator_sample
from ..estimator.transported import decayed
from ..filter import _kernels as K
from ..filter._step_kernel import Aim, whole_step
from .. import mujoco_calls as mj

DONE, REDO, PLANT, ESTIMATE = 0, 1, 2, 3
"""How :func:`advance` ended: every step asked for done; step ``done`` is Python's from its start (nothing of it was
kept); the plant's check failed after step ``done`` (its row is not written: Python raises the plant's error); step
``done``'s row is written and the plant stepped, but the estimator's update is Python's (a refused increment or a
failed self-check)."""


# ---------------------------------------------- what advance reads and writes (packed by compiled_chunk.py)
# MuJoCo's model and data are handles (mujoco_calls.handle); the arrays are the objects' own (written in place).
class PlantArgs(NamedTuple):
    """The plant (:class:`~iclsafe.plants.MujocoPlant`): its model and data handles, the data's ``qpos``, ``qvel``,
    ``ctrl``, ``time`` and ``nefc`` (one-element views), its warnings' counters ``warning_number`` and which of them
    say MuJoCo reset the state (``bad_warnings``, int64), the input limits ``lo``, ``hi`` ``(m,)`` and the step ``dt``
    [s]."""

    model: int
    data: int
    qpos: np.ndarray
    qvel: np.ndarray
    ctrl: np.ndarray
    time: np.ndarray
    nefc: np.ndarray
    warning_number: np.ndarray
    bad_warnings: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    dt: float


class ServoArgs(NamedTuple):
    """The servos' known terms (:func:`~iclsafe.mjcf.servo_terms`, placeholders where ``active`` is False): ``K``,
    ``D`` ``(nv, nv)`` and ``c`` ``(nv,)`` of their force at ctrl 0; and where ``boxed`` (force-limited servos,
    :class:`~iclsafe.dynamics.servo_box.ServoForceBox`) their ``actuators`` (int64), ``gain``, ``bias`` ``(k, 3)``
    and force range, the nominal data's ``actuator_length`` and ``actuator_velocity``, the static box ``lower``,
    ``upper`` and this step's box ``box_lower``, ``box_upper`` ``(nu,)`` (written here)."""

    active: bool
    K: np.ndarray
    D: np.ndarray
    c: np.ndarray
    boxed: bool
    actuators: np.ndarray
    gain: np.ndarray
    bias: np.ndarray
    force_lower: np.ndarray
    force_upper: np.ndarray
    length: np.ndarray
    velocity: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    box_lower: np.ndarray
    box_upper: np.ndarray


class NominalArgs(NamedTuple):
    """The nominal model (:class:`~iclsafe.dynamics.EulerLagrangeDynamics`): its model and data handles, the data's
    ``qpos``, ``qvel``, the dynamics' ``Mbar`` ``(nv, nv)``, ``cbar``, ``f_known`` ``(nv,)`` (written here), the data's
    ``qfrc_bias`` and ``qfrc_passive``, the dynamics' last velocity ``v_last``, and the barrier coordinates' gathers:
    ``sources`` (the data's ``site_xpos``, ``xpos`` flattened and ``qpos``), ``gather_source`` and ``gather_index`` per
    coordinate, into ``ys`` (the fused table's), and the :class:`ServoArgs`."""

    model: int
    data: int
    qpos: np.ndarray
    qvel: np.ndarray
    Mbar: np.ndarray
    cbar: np.ndarray
    f_known: np.ndarray
    bias: np.ndarray
    passive: np.ndarray
    v_last: np.ndarray
    sources: tuple  # type: ignore[type-arg]
    gather_source: np.ndarray
    gather_index: np.ndarray
    ys: np.ndarray
    servo: ServoArgs


class TaskArgs(NamedTuple):
    """A :class:`~iclsafe.control.TaskSpaceComputedTorque`'s part (``is_task`` False and placeholders for a joint-space
    controller): the nominal model and data handles, the data's ``site_xpos`` flattened, the site and its body, the
    ``axes`` kept (int64), ``(3, nv)`` buffers ``jacp`` and ``jacp_dot``, the gains ``kp``, ``kd`` and ``damping``."""

    is_task: bool
    model: int
    data: int
    site_xpos: np.ndarray
    site: int
    body: int
    axes: np.ndarray
    jacp: np.ndarray
    jacp_dot: np.ndarray
    kp: float
    kd: float
    damping: float


class ControlArgs(NamedTuple):
    """The nominal controller: its reference table ``positions``, ``velocities``, ``accelerations`` (one row per step
    of the chunk), the joint gains ``kp``, ``kd`` ``(nq,)`` and ``error_limit`` (used when ``limited``), the dynamics'
    ``fixed_inertia``, ``implicit_dt``, ``dofs`` and ``B_pinv`` (:func:`~iclsafe.dynamics._dynamics_kernels.inverse_dynamics`),
    the parameters it uses (``fixed_theta`` when ``use_fixed``, else the estimate) and its :class:`TaskArgs`."""

    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    kp: np.ndarray
    kd: np.ndarray
    error_limit: float
    limited: bool
    fixed_inertia: np.ndarray
    implicit_dt: float
    dofs: np.ndarray
    B_pinv: np.ndarray
    fixed_theta: np.ndarray
    use_fixed: bool
    task: TaskArgs


class FilterArgs(NamedTuple):
    """The safety filter: the rows' ``prepare`` structure (:meth:`~iclsafe.rows.RowBuilder.step_arguments`), the mode's
    code and the parameter set's ``kind``, ``p1``, ``p2``, ``use_transport``, the truth (``truth``, or ``no_truth``
    where the filter has none), the parameter box ``box_lower``, ``box_upper`` and its ``diameter``, the QP's
    ``weight``, the input box ``lo``, ``hi`` ``(m,)``, the number of rows ``n_rows``, ``linearisations``, the
    solver's ``max_iter`` and the ``active_tolerance``. Each step's start backoff is the filter's own
    (:func:`~iclsafe.filter._kernels.start_backoff` of the step's box, which moves with the state for force-limited
    servos)."""

    prepare: tuple  # type: ignore[type-arg]
    mode: int
    kind: int
    p1: np.ndarray
    p2: np.ndarray
    use_transport: bool
    no_truth: np.ndarray
    truth: np.ndarray
    box_lower: np.ndarray
    box_upper: np.ndarray
    diameter: float
    weight: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    n_rows: int
    linearisations: int
    max_iter: int
    active_tolerance: float


class EstimatorArgs(NamedTuple):
    """The ICL estimator (:class:`~iclsafe.estimator.ICLEstimator`): its update ``A``, ``c``, the window's rings
    ``Y_ring``, ``z_ring``, the transported set's ``basis``, ``decay``, ``anchor`` and ``theta0`` (its start), the
    estimate ``theta`` and ``scalars`` (:meth:`~iclsafe.estimator.ICLEstimator.pack`; written here), ``window`` and
    ``sample_steps``, the self-check's settings ``self_check`` and ``data_tolerance``, ``vartheta_bar`` (the certificate's
    value at its start or last restart),
    ``theta_bar``, the stack ``S``, ``r`` and the :class:`~iclsafe.estimator._kernels.SampleSettings` (a sample is
    taken here, :func:`~iclsafe.estimator._kernels.sample`, writing the arrays in place)."""

    A: np.ndarray
    c: np.ndarray
    Y_ring: np.ndarray
    z_ring: np.ndarray
    basis: np.ndarray
    decay: np.ndarray
    anchor: np.ndarray
    theta0: np.ndarray
    theta: np.ndarray
    scalars: np.ndarray
    window: int
    sample_steps: int
    self_check: bool
    data_tolerance: float
    vartheta_bar: float
    theta_bar: float
    S: np.ndarray
    r: np.ndarray
    sample: SampleSettings


class DataArgs(NamedTuple):
    """The ICL data of a step (:func:`~iclsafe.dynamics._dynamics_kernels.icl_increment`): the dynamics' regressor
    buffer ``Y`` ``(n, p)``, ``hB``, whether damping is ``implicit``, the ``fixed_inertia`` and the uncertain ``dofs``."""

    Y: np.ndarray
    hB: np.ndarray
    implicit: bool
    fixed_inertia: np.ndarray
    dofs: np.ndarray


class TraceArgs(NamedTuple):
    """The trace's columns (:class:`~iclsafe.simulation.Trace`, one row per step, written here) and this run's
    ``truth`` ``(p,)``."""

    q: np.ndarray
    v: np.ndarray
    points: np.ndarray
    reference: np.ndarray
    u_nom: np.ndarray
    u: np.ndarray
    h: np.ndarray
    psi: np.ndarray
    theta_con: np.ndarray
    slack: np.ndarray
    theta_hat: np.ndarray
    theta_ub: np.ndarray
    lambda_min: np.ndarray
    theta_true: np.ndarray
    active: np.ndarray
    infeasible: np.ndarray
    truth: np.ndarray


class StepRow(NamedTuple):
    """One feasible step's trace row (:func:`_write_row`)."""

    q: np.ndarray
    v: np.ndarray
    y: np.ndarray
    reference: np.ndarray
    u_nom: np.ndarray
    u: np.ndarray
    h: np.ndarray
    psi: np.ndarray
    theta_con: np.ndarray
    theta_hat: np.ndarray
    theta_ub: float
    lambda_min: float
    active: bool


@inline_jit
def _nominal(nominal):  # type: ignore[no-untyped-def]
    """:meth:`EulerLagrangeDynamics.update` at the state already written into the nominal data, and the barrier
    coordinates there (the affine sets' gathers from the data's arrays; their Jacobians are fixed): ``nominal`` is the
    :class:`NominalArgs`."""
    model, data, qpos, qvel, Mbar, cbar, f_known, bias, passive, v_last, sources, source, index, ys, servo = nominal
    mj.fwd_position(model, data)
    mj.fwd_velocity(model, data)
    mj.full_m(model, data, Mbar)
    cbar[:] = bias
    f_known[:] = passive
    if servo.active:
        servo_force(servo.K, servo.D, servo.c, qpos, qvel, f_known)
    if servo.boxed:
        servo_box(servo.actuators, servo.gain, servo.bias, servo.force_lower, servo.force_upper, servo.length, servo.velocity,
                  servo.lower, servo.upper, servo.box_lower, servo.box_upper)
    v_last[:] = qvel
    for r in range(ys.size):
        ys[r] = sources[source[r]][index[r]]


@inline_jit
def _task_command(task, v, position, velocity, acceleration):  # type: ignore[no-untyped-def]
    """:meth:`TaskSpaceComputedTorque.compute`'s command ``qddot`` at the nominal data (the site's point, Jacobian and
    its derivative there, as :meth:`~iclsafe.barriers.SitePosition.evaluate` gives them); ``task``: the
    :class:`TaskArgs`."""
    _, model, data, site_xpos, site, body, axes, jacp, jacp_dot, kp, kd, damping = task
    mj.jac_site(model, data, jacp, site)
    point = site_xpos[3 * site : 3 * site + 3]
    mj.jac_dot(model, data, jacp_dot, point, body)
    k, nv = axes.size, jacp.shape[1]
    p, J, Jdot = np.empty(k), np.empty((k, nv)), np.empty((k, nv))
    for r in range(k):
        p[r] = point[axes[r]]
        J[r] = jacp[axes[r]]
        Jdot[r] = jacp_dot[axes[r]]
    return task_space_command(J, Jdot, v, p, position, velocity, acceleration, kp, kd, damping)


@inline_jit
def _command(control, q, v, i):  # type: ignore[no-untyped-def]
    """The nominal controller's commanded acceleration ``qddot`` ``(nv,)`` at row ``i`` of its reference table
    (:class:`ComputedTorque`'s, or :class:`TaskSpaceComputedTorque`'s where ``control``'s task part says so);
    ``control``: the :class:`ControlArgs`."""
    positions, velocities, accelerations, kp, kd = control.positions, control.velocities, control.accelerations, control.kp, control.kd
    error_limit, limited, task = control.error_limit, control.limited, control.task
    if task.is_task:
        return _task_command(task, v, positions[i], velocities[i], accelerations[i])
    n = q.size
    command = np.empty(n)
    for j in range(n):
        error = positions[i, j] - q[j]
        if limited:
            error = min(max(error, -error_limit), error_limit)
        command[j] = accelerations[i, j] + kd[j] * (velocities[i, j] - v[j]) + kp[j] * error
    return command


@inline_jit
def _nominal_input(control, q, v, theta, i, Mbar, cbar, f_known, v_last):  # type: ignore[no-untyped-def]
    """The nominal controller's ``compute`` at row ``i`` of its reference table: ``(u_nom, reference position)``
    (:func:`_command`, then the Euler-Lagrange form's inverse dynamics); ``control``: the :class:`ControlArgs`."""
    command = _command(control, q, v, i)
    u_nom = inverse_dynamics(theta, Mbar, control.fixed_inertia, control.implicit_dt, control.dofs, cbar, v_last, f_known,
                             control.B_pinv, command)
    return u_nom, control.positions[i]


@inline_jit
def _bound_args(filt, estimator, theta):  # type: ignore[no-untyped-def]
    """:meth:`SafetyFilter._bound_args` from the estimator's state: the step's
    :class:`~iclsafe.filter._kernels.BoundInputs` (``filt``: :class:`FilterArgs`, ``estimator``: :class:`EstimatorArgs`)."""
    mode, kind, p1, p2, use_transport, no_truth, truth = filt.mode, filt.kind, filt.p1, filt.p2, filt.use_transport, filt.no_truth, filt.truth
    scalars, basis, decay, anchor, theta0 = estimator.scalars, estimator.basis, estimator.decay, estimator.anchor, estimator.theta0
    vartheta_bar = estimator.vartheta_bar
    p = theta.size
    if mode != K.ICL:
        eye = np.eye(p)
        return K.BoundInputs(mode, kind, p1, p2, no_truth, 0.0, False, eye, np.ones(p), eye, np.zeros(p), 0.0, truth)
    theta_ub = scalars[THETA_UB]
    if not use_transport:
        eye = np.eye(p)
        return K.BoundInputs(mode, kind, p1, p2, theta, theta_ub, False, eye, np.ones(p), eye, np.zeros(p), 0.0, truth)
    allowance = scalars[FLOOR] + 8 * p * 2.220446049250313e-16 * (int(scalars[STEPS_TOTAL]) + 1) * scalars[PHI_NORM] * vartheta_bar
    decay_n = decayed(decay, int(scalars[SINCE_SAMPLE]))
    return K.BoundInputs(mode, kind, p1, p2, theta, theta_ub, True, basis, decay_n, anchor, theta0, allowance, truth)


@inline_jit
def _estimate(estimator, Y, z):  # type: ignore[no-untyped-def]
    """The estimator's step (:meth:`ICLEstimator.update` and ``_advance``) when the increment is accepted and the
    self-check passes (``estimator``: :class:`EstimatorArgs`): ``(done, sample due)``; ``done = False`` leaves
    everything as it was (Python's step)."""
    A, c, Y_ring, z_ring, theta, scalars = estimator.A, estimator.c, estimator.Y_ring, estimator.z_ring, estimator.theta, estimator.scalars
    window, sample_steps, self_check = estimator.window, estimator.sample_steps, estimator.self_check
    data_tolerance, theta_bar = estimator.data_tolerance, estimator.theta_bar
    accepted, residual, threshold = estimator_check(Y, z, theta, scalars[THETA_UB], self_check, data_tolerance, theta_bar,
                                                    2.220446049250313e-16)
    if not accepted or residual > threshold:
        return False, False
    updates = int(scalars[UPDATES])
    theta[:] = estimator_advance(A, theta, c, Y, z, accepted, Y_ring, z_ring, updates % window)
    contraction, floor_increment = scalars[CONTRACTION], scalars[FLOOR_INCREMENT]
    scalars[THETA_UB] = contraction * scalars[THETA_UB] + floor_increment
    scalars[FLOOR] = contraction * scalars[FLOOR] + floor_increment
    scalars[PHI_NORM] *= contraction
    scalars[SINCE_SAMPLE] += 1.0
    scalars[UPDATES] += 1.0
    scalars[STEPS_TOTAL] += 1.0
    k = updates + 1 - window
    return True, k >= 0 and k % sample_steps == 0


@inline_jit
def _filter(filt, estimator, u_nom, lo, hi):  # type: ignore[no-untyped-def]
    """:meth:`SafetyFilter.__call__` for a step its one-call path verifies: ``(usual, u, h, psi, y, theta_con, active)``;
    ``usual = False`` for anything else (an unusable estimate, an unverified or infeasible step: Python's step).
    ``filt``: :class:`FilterArgs`, ``estimator``: :class:`EstimatorArgs`; ``lo``, ``hi`` this step's input box."""
    theta, scalars = estimator.theta, estimator.scalars
    none = (False, u_nom, u_nom, u_nom, u_nom, u_nom, False)
    if filt.mode == K.ICL and not (math.isfinite(np.sum(theta * theta)) and math.isfinite(scalars[THETA_UB]) and scalars[THETA_UB] >= 0.0):
        return none
    args = _bound_args(filt, estimator, theta)
    aim = Aim(u_nom, filt.weight, lo, hi, filt.max_iter)
    backoff = np.empty(filt.n_rows)
    K.start_backoff(lo, hi, u_nom, backoff)  # (SafetyFilter._backoff of this step's box)
    out = whole_step(args, filt.box_lower, filt.box_upper, filt.diameter, filt.prepare, aim, backoff, filt.linearisations)
    if out is None:
        return none
    usual, verified, built, solves, u, _, problem = out.outcome
    if not (usual and verified):
        return none
    active = False
    if solves > 0 or built > 1:
        _, active = K.applied(u, lo, hi, u_nom, lo, hi, filt.active_tolerance)
    return True, u, out.h, out.psi, out.y, problem.theta_con, active


@inline_jit
def _filter_and_step(plant, servo, filt, estimator, u_nom):  # type: ignore[no-untyped-def]
    """Steps 3-4 of :func:`advance` (and :func:`advance_rigid`): the filter on this step's input box (the servos' where
    they are force-limited), then the plant's ``mj_step`` on the clipped input and its checks: ``(code, u, applied, h,
    psi, y, theta_con, active, start)``, ``code`` :data:`DONE` (the step went through), :data:`REDO` (the filter's
    step is Python's; the plant did not move) or :data:`PLANT` (the plant's check failed), ``start`` the plant's time
    before its step."""
    p_model, p_data, _, _, p_ctrl, p_time, p_nefc, warning_number, bad_warnings, p_lo, p_hi, dt = plant
    lo, hi = (servo.box_lower, servo.box_upper) if servo.boxed else (filt.lo, filt.hi)
    usual, u, h, psi, y, theta_con, active = _filter(filt, estimator, u_nom, lo, hi)
    if not usual:
        return REDO, u, u, h, psi, y, theta_con, active, 0.0
    applied = np.minimum(np.maximum(u, p_lo), p_hi)
    p_ctrl[:] = applied
    start = p_time[0]
    mj.step(p_model, p_data)
    if abs(p_time[0] - (start + dt)) > 0.5 * dt or p_nefc[0] != 0 or (start == 0.0 and _warned(warning_number, bad_warnings)):
        return PLANT, u, applied, h, psi, y, theta_con, active, start
    return DONE, u, applied, h, psi, y, theta_con, active, start


@inline_jit
def _learn(estimator, trace, row, values, Y, z):  # type: ignore[no-untyped-def]
    """The end of a step in both chunks: the estimator's step on the data ``(Y, z)`` (:func:`_estimate`), the step's
    trace row ``values`` (a :class:`StepRow`) at ``row``, and the sample when one is due; ``False``: the update is
    Python's (the row is written, nothing of the estimator changed)."""
    done, sample = _estimate(estimator, Y, z)
    _write_row(trace, row, values)
    if done and sample:
        E = estimator
        estimator_sample(E.Y_ring, E.z_ring, E.S, E.r, E.A, E.c, E.basis, E.decay, E.anchor, E.scalars, E.sample)
    return done


@inline_jit
def _warned(warning_number, bad_warnings):  # type: ignore[no-untyped-def]
    """Whether one of the warnings ``bad_warnings`` was counted (:meth:`~iclsafe.plants.MujocoPlant.check_step` reads
    them after a step from time 0, where a reset would not show in the time)."""
    for w in bad_warnings:
        if warning_number[w] != 0:
            return True
    return False


@inline_jit
def _write_row(trace, row, values):  # type: ignore[no-untyped-def]
    """:meth:`Trace.record` of a feasible step (slack 0, not infeasible) into ``trace`` (:class:`TraceArgs`): ``values``
    is its :class:`StepRow`."""
    q, v, y, reference, u_nom, u, h, psi, theta_con, theta, theta_ub, lambda_min, active = values
    T_q, T_v, T_points, T_reference, T_u_nom, T_u, T_h, T_psi, T_theta_con, T_slack, T_theta_hat, T_theta_ub, T_lambda_min, \
        T_theta_true, T_active, T_infeasible, truth = trace
    T_q[row] = q
    T_v[row] = v
    T_points[row] = y
    T_reference[row] = reference
    T_u_nom[row] = u_nom
    T_u[row] = u
    T_h[row] = h
    T_psi[row] = psi
    T_theta_con[row] = theta_con
    T_slack[row] = 0.0
    T_theta_hat[row] = theta
    T_theta_ub[row] = theta_ub
    T_lambda_min[row] = lambda_min
    T_theta_true[row] = truth
    T_active[row] = active
    T_infeasible[row] = False


@jit
def advance(plant, nominal, control, filt, estimator, data, trace, row, i, n):  # type: ignore[no-untyped-def]
    """Up to ``n`` steps from trace row ``row`` and reference row ``i``: ``(done, code, z, u_last, start)``, for the
    :class:`PlantArgs`, :class:`NominalArgs`, :class:`ControlArgs`, :class:`FilterArgs`, :class:`EstimatorArgs`,
    :class:`DataArgs` and :class:`TraceArgs`.

    ``done`` steps were completed here (rows ``row .. row + done - 1`` written); ``code`` says why it stopped
    (:data:`DONE` ... :data:`ESTIMATE`); ``z`` is the data increment of step ``done`` for :data:`ESTIMATE` (its ``Y`` is
    in the dynamics' buffer); ``u_last`` the filter's last input; ``start`` the plant's time before the step of a
    :data:`PLANT` end. The arguments' arrays are used as :func:`~iclsafe._borrow.borrow`-ed views (the caller holds
    them); ``z`` and ``u_last`` are arrays of their own."""
    # (every array of the arguments is the caller's: borrowed, so the steps count no references on them)
    plant, nominal, control, filt, estimator, data, trace = borrow((plant, nominal, control, filt, estimator, data, trace))
    p_qpos, p_qvel, dt = plant.qpos, plant.qvel, plant.dt
    n_qpos, n_qvel = nominal.qpos, nominal.qvel
    fixed_theta, use_fixed = control.fixed_theta, control.use_fixed
    Y, hB, implicit, fixed_inertia, dofs = data
    theta, scalars = estimator.theta, estimator.scalars
    Mbar, cbar, f_known, v_last = nominal.Mbar, nominal.cbar, nominal.f_known, nominal.v_last
    u_last = np.zeros(filt.lo.size)
    z = np.zeros(Y.shape[0])
    for s in range(n):
        q = p_qpos.copy()
        v = p_qvel.copy()
        # 1-2. the nominal model and input
        n_qpos[:] = q
        n_qvel[:] = v
        _nominal(nominal)
        u_nom, reference = _nominal_input(control, q, v, fixed_theta if use_fixed else theta, i + s, Mbar, cbar, f_known, v_last)
        if not math.isfinite(np.sum(u_nom * u_nom)):
            return s, REDO, z, u_last, 0.0
        # 3-4. the filter and the plant
        code, u, applied, h, psi, y, theta_con, active, start = _filter_and_step(plant, nominal.servo, filt, estimator, u_nom)
        if code == REDO:
            return s, REDO, z, u_last, 0.0
        u_last = u.copy()
        if code == PLANT:
            return s, PLANT, z, u_last, start
        # 5. the estimator's data and step
        theta_before = theta.copy()
        theta_ub_before = scalars[THETA_UB]
        z = icl_increment(Y, Mbar, cbar, dt, v_last, p_qvel.copy(), implicit, dofs, hB, applied, f_known, fixed_inertia)
        # 5-6. the estimator's step (the sample when due) and the row
        row_values = StepRow(q, v, y, reference, u_nom, applied, h, psi, theta_con, theta_before, theta_ub_before,
                             scalars[LAMBDA_MIN], active)
        if not _learn(estimator, trace, row + s, row_values, Y, z):
            return s, ESTIMATE, z, u_last, 0.0
    return n, DONE, z, u_last, 0.0


# ------------------------------------------------------------------------- the rigid-body form
class RigidNominalArgs(NamedTuple):
    """The nominal model of the rigid-body form (:class:`~iclsafe.dynamics.RigidBodyDynamics`): its update's
    :class:`~iclsafe.dynamics._body_kernels.RigidUpdate` (the dynamics' arrays and the nominal data's handle), the
    data's ``qpos``, ``qvel``, the barrier coordinates' gathers as in :class:`NominalArgs` (``sources``,
    ``gather_source``, ``gather_index``, into ``ys``) and the :class:`ServoArgs`."""

    update: RigidUpdate
    qpos: np.ndarray
    qvel: np.ndarray
    sources: tuple  # type: ignore[type-arg]
    gather_source: np.ndarray
    gather_index: np.ndarray
    ys: np.ndarray
    servo: ServoArgs


class RigidDataArgs(NamedTuple):
    """The rigid-body form's ICL data (:func:`~iclsafe.dynamics._body_kernels.rigid_increment`): the dynamics'
    regressor buffer ``Y`` ``(nv, p)``, its input map ``B`` ``(nv, m)`` and step ``dt`` [s]."""

    Y: np.ndarray
    B: np.ndarray
    dt: float


@inline_jit
def _rigid_nominal(nominal):  # type: ignore[no-untyped-def]
    """:meth:`RigidBodyDynamics.update` at the state already written into the nominal data, and the barrier coordinates
    there; ``nominal`` is the :class:`RigidNominalArgs`."""
    update, qpos, qvel, sources, source, index, ys, servo = nominal
    update.v[:] = qvel
    rigid_update(update)
    if servo.active:
        servo_force(servo.K, servo.D, servo.c, qpos, update.v, update.f_0)
    if servo.boxed:
        servo_box(servo.actuators, servo.gain, servo.bias, servo.force_lower, servo.force_upper, servo.length, servo.velocity,
                  servo.lower, servo.upper, servo.box_lower, servo.box_upper)
    for r in range(ys.size):
        ys[r] = sources[source[r]][index[r]]


@jit
def advance_rigid(plant, nominal, control, filt, estimator, data, trace, row, i, n):  # type: ignore[no-untyped-def]
    """:func:`advance` for the rigid-body form: the same steps for the :class:`PlantArgs`, :class:`RigidNominalArgs`,
    :class:`ControlArgs` (its ``B_pinv``; the Euler-Lagrange fields unread), :class:`FilterArgs`,
    :class:`EstimatorArgs`, :class:`RigidDataArgs` and :class:`TraceArgs`, with this form's update, inverse dynamics
    and ICL data (:mod:`iclsafe.dynamics._body_kernels`). Returns as :func:`advance` does."""
    plant, nominal, control, filt, estimator, data, trace = borrow((plant, nominal, control, filt, estimator, data, trace))
    p_qpos, p_qvel = plant.qpos, plant.qvel
    n_qpos, n_qvel, up = nominal.qpos, nominal.qvel, nominal.update
    fixed_theta, use_fixed = control.fixed_theta, control.use_fixed
    Y, B, form_dt = data
    theta, scalars = estimator.theta, estimator.scalars
    u_last = np.zeros(filt.lo.size)
    z = np.zeros(Y.shape[0])
    for s in range(n):
        q = p_qpos.copy()
        v = p_qvel.copy()
        # 1-2. the nominal model and input
        n_qpos[:] = q
        n_qvel[:] = v
        _rigid_nominal(nominal)
        command = _command(control, q, v, i + s)
        u_nom = rigid_inverse_dynamics(up.M_f, up.M_theta, up.C_theta, up.f_0, control.B_pinv, fixed_theta if use_fixed else theta,
                                       command)
        reference = control.positions[i + s]
        if not math.isfinite(np.sum(u_nom * u_nom)):
            return s, REDO, z, u_last, 0.0
        # 3-4. the filter and the plant
        code, u, applied, h, psi, y, theta_con, active, start = _filter_and_step(plant, nominal.servo, filt, estimator, u_nom)
        if code == REDO:
            return s, REDO, z, u_last, 0.0
        u_last = u.copy()
        if code == PLANT:
            return s, PLANT, z, u_last, start
        # 5. the estimator's data and step
        theta_before = theta.copy()
        theta_ub_before = scalars[THETA_UB]
        z = rigid_increment(up.M_f, up.M_theta, up.C_theta, up.f_0, B, form_dt, up.v, p_qvel.copy(), applied, Y)
        # 5-6. the estimator's step (the sample when due) and the row
        row_values = StepRow(q, v, y, reference, u_nom, applied, h, psi, theta_con, theta_before, theta_ub_before,
                             scalars[LAMBDA_MIN], active)
        if not _learn(estimator, trace, row + s, row_values, Y, z):
            return s, ESTIMATE, z, u_last, 0.0
    return n, DONE, z, u_last, 0.0


# ------------------------------------------------------------------------- the paper form
class RegressorPlantArgs(NamedTuple):
    """The paper-form plant (:class:`~iclsafe.plants.EulerPlant`): its state ``x`` ``(n,)`` (a copy, stepped here in
    place), the true parameters ``truth`` ``(p,)``, the input limits ``lo``, ``hi`` ``(m,)``, the step ``dt`` [s] and
    the global number ``k0`` of the chunk's first step (its time is ``k0 dt``)."""

    x: np.ndarray
    truth: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    dt: float
    k0: int


class RegressorNominalArgs(NamedTuple):
    """The controller's model (:class:`~iclsafe.dynamics.RegressorDynamics`): the model's compiled regressor ``form``
    (:mod:`~iclsafe.dynamics.compiled_regressor`), the dynamics' buffers ``x`` ``(n,)``, ``Y`` ``(n, p)`` and ``g``
    ``(n, m)`` (written here, as its update does), ``g_pinv`` ``(m, n)`` and the ICL data's ``Y_k`` ``(n, p)``."""

    form: tuple  # type: ignore[type-arg]
    x: np.ndarray
    Y: np.ndarray
    g: np.ndarray
    g_pinv: np.ndarray
    Y_k: np.ndarray


class TrackingArgs(NamedTuple):
    """A :class:`~iclsafe.control.FirstOrderTracking`: its reference table ``positions``, ``velocities`` (one row per
    step of the chunk), its gain per state ``gain`` ``(n,)`` [1/s] and the parameters it uses (``fixed_theta`` when
    ``use_fixed``, else the estimate)."""

    positions: np.ndarray
    velocities: np.ndarray
    gain: np.ndarray
    fixed_theta: np.ndarray
    use_fixed: bool


@jit
def advance_regressor(plant, nominal, control, filt, estimator, trace, row, i, n):  # type: ignore[no-untyped-def]
    """:func:`advance` for the paper form: up to ``n`` steps from trace row ``row`` and reference row ``i``, for the
    :class:`RegressorPlantArgs`, :class:`RegressorNominalArgs`, :class:`TrackingArgs`, :class:`FilterArgs`,
    :class:`EstimatorArgs` and :class:`TraceArgs`: ``(done, code, z, u_last, 0.0)`` as :func:`advance` returns them
    (never :data:`PLANT`: a step whose next state is not finite is handed back as :data:`REDO`, and Python's step
    raises the plant's fault). The step is ``ClosedLoop._step``'s: ``Y(x, t)``, ``u_nom = g^+ (xdot_d - K (x - x_d) -
    Y theta)``, the filter's whole step, the plant's Euler step at the truth (the same ``Y``: the same state and time),
    the ICL data and the estimator's step, the row. ``z`` is the data increment of step ``done`` for :data:`ESTIMATE`
    (its ``Y_k`` is in the dynamics' buffer); the plant's ``x`` has then moved ``done + 1`` steps."""
    plant, nominal, control, filt, estimator, trace = borrow((plant, nominal, control, filt, estimator, trace))
    x, truth, p_lo, p_hi, dt, k0 = plant
    form, xs, Y, g, g_pinv, Y_k = nominal
    positions, velocities, gain, fixed_theta, use_fixed = control
    theta, scalars = estimator.theta, estimator.scalars
    u_last = np.zeros(filt.lo.size)
    z = np.zeros(x.size)
    v = np.zeros(0)
    for s in range(n):
        q = x.copy()
        t = float(k0 + s) * dt
        # 1-2. the model at the state, and the nominal input
        xs[:] = q
        regressor_into(form, xs, t, Y)
        r = i + s
        command = np.empty(q.size)
        for j in range(q.size):
            command[j] = velocities[r, j] - gain[j] * (q[j] - positions[r, j])
        u_nom = regressor_inverse(g_pinv, Y, fixed_theta if use_fixed else theta, command)
        if not math.isfinite(np.sum(u_nom * u_nom)):
            return s, REDO, z, u_last, 0.0
        # 3. the filter
        usual, u, h, psi, y, theta_con, active = _filter(filt, estimator, u_nom, filt.lo, filt.hi)
        if not usual:
            return s, REDO, z, u_last, 0.0
        # 4. the plant
        applied = np.minimum(np.maximum(u, p_lo), p_hi)
        x_next = euler_step(q, Y, g, truth, applied, dt)
        if not math.isfinite(squared_norm(x_next)):
            return s, REDO, z, u_last, 0.0
        x[:] = x_next
        u_last = u.copy()
        # 5. the estimator's data and step
        theta_before = theta.copy()
        theta_ub_before = scalars[THETA_UB]
        z = regressor_increment(q, x_next, Y, g, applied, dt, Y_k)
        # 5-6. the estimator's step (the sample when due) and the row
        row_values = StepRow(q, v, y, positions[r], u_nom, applied, h, psi, theta_con, theta_before, theta_ub_before,
                             scalars[LAMBDA_MIN], active)
        if not _learn(estimator, trace, row + s, row_values, Y_k, z):
            return s, ESTIMATE, z, u_last, 0.0
    return n, DONE, z, u_last, 0.0
