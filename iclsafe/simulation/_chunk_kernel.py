"""Many physics steps of :meth:`~iclsafe.simulation.ClosedLoop._step` in one compiled call (:func:`advance`).

Where every part of the loop has compiled code (see :mod:`iclsafe.simulation.compiled_chunk` for which), one call
runs up to ``n`` steps of the closed loop with no Python between them, in the order of ``ClosedLoop._step``:

1. the nominal model at the measured state (``mj_fwdPosition``, ``mj_fwdVelocity``, ``mj_fullM``, called from
   compiled code: :mod:`iclsafe.mujoco_calls`) and the barrier coordinates there;
2. the nominal input (computed torque, in joints or at a site, on the controller's reference table);
3. the filter's whole step (:func:`~iclsafe.filter._step_kernel.whole_step`: context, rows, bound, QP, check);
4. the plant's step (``mj_step``) and its checks;
5. the ICL data increment and the estimator's step (self-check, update, certificate, counters);
6. the trace row.

Each function it calls is the one the per-step path calls, with the same arguments, so a step done here gives
bitwise the numbers of the same step done there (``tests/test_compiled_chunk.py`` compares whole runs). What the
usual path does not cover ends the call early with a code that says where (:data:`REDO`, :data:`PLANT`,
:data:`ESTIMATE`, :data:`SAMPLE`), and Python does the rest of that step with the per-step code.
"""

from __future__ import annotations

import math

import numpy as np

from .._jit import jit
from ..control.task_space import task_space_command
from ..dynamics._dynamics_kernels import icl_increment, inverse_dynamics
from ..estimator._kernels import advance as estimator_advance
from ..estimator._kernels import check as estimator_check
from ..filter import _kernels as K
from ..filter._step_kernel import Aim, whole_step
from .. import mujoco_calls as mj

DONE, REDO, PLANT, ESTIMATE, SAMPLE = 0, 1, 2, 3, 4
"""How :func:`advance` ended: every step asked for done; step ``done`` is Python's from its start (nothing of it was
kept); the plant's check failed after step ``done`` (its row is not written: Python raises the plant's error); step
``done``'s row is written and the plant stepped, but the estimator's update is Python's (a refused increment or a
failed self-check); step ``done - 1`` closed a window on the sampling grid (Python takes the sample)."""

# the estimator's scalars in ``scalars`` (ICLEstimator.pack)
THETA_UB, FLOOR, PHI_NORM, SINCE_SAMPLE, UPDATES, STEPS_TOTAL, CONTRACTION, FLOOR_INCREMENT, LAMBDA_MIN = range(9)


@jit
def _power(x, n):  # type: ignore[no-untyped-def]
    """``x ** n`` elementwise for an integer ``n >= 0``, as NumPy computes it (``x * x`` for 2, ``pow`` otherwise)."""
    out = np.empty(x.size)
    for j in range(x.size):
        if n == 0:
            out[j] = 1.0
        elif n == 1:
            out[j] = x[j]
        elif n == 2:
            out[j] = x[j] * x[j]
        else:
            out[j] = math.pow(x[j], float(n))
    return out


@jit
def _nominal(nominal):  # type: ignore[no-untyped-def]
    """:meth:`EulerLagrangeDynamics.update` at the state already written into the nominal data, and the barrier
    coordinates there (the affine sets' gathers from the data's arrays; their Jacobians are fixed)."""
    model, data, _, qvel, Mbar, cbar, f_known, bias, passive, v_last, sources, source, index, ys = nominal
    mj.fwd_position(model, data)
    mj.fwd_velocity(model, data)
    mj.full_m(model, data, Mbar)
    cbar[:] = bias
    f_known[:] = passive
    v_last[:] = qvel
    for r in range(ys.size):
        ys[r] = sources[source[r]][index[r]]


@jit
def _task_command(task, v, position, velocity, acceleration):  # type: ignore[no-untyped-def]
    """:meth:`TaskSpaceComputedTorque.compute`'s command ``qddot`` at the nominal data (the site's point, Jacobian and
    its derivative there, as :meth:`~iclsafe.barriers.SitePosition.evaluate` gives them)."""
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


@jit
def _nominal_input(control, q, v, theta, i, Mbar, cbar, f_known, v_last):  # type: ignore[no-untyped-def]
    """The nominal controller's ``compute`` at row ``i`` of its reference table: ``(u_nom, reference position)``
    (:class:`ComputedTorque`, or :class:`TaskSpaceComputedTorque` where ``control``'s task part says so)."""
    positions, velocities, accelerations, kp, kd, error_limit, limited, fixed_inertia, implicit_dt, dofs, B_pinv = control[:11]
    task = control[13]
    if task[0]:
        command = _task_command(task, v, positions[i], velocities[i], accelerations[i])
    else:
        n = q.size
        command = np.empty(n)
        for j in range(n):
            error = positions[i, j] - q[j]
            if limited:
                error = min(max(error, -error_limit), error_limit)
            command[j] = accelerations[i, j] + kd[j] * (velocities[i, j] - v[j]) + kp[j] * error
    return inverse_dynamics(theta, Mbar, fixed_inertia, implicit_dt, dofs, cbar, v_last, f_known, B_pinv, command), positions[i]


@jit
def _bound_args(filt, estimator, theta):  # type: ignore[no-untyped-def]
    """:meth:`SafetyFilter._bound_args` from the estimator's state: the step's
    :class:`~iclsafe.filter._kernels.BoundInputs`."""
    mode, kind, p1, p2, use_transport, no_truth, truth = filt[1], filt[2], filt[3], filt[4], filt[5], filt[6], filt[7]
    scalars, basis, decay, anchor, theta0, vartheta_bar = estimator[9], estimator[4], estimator[5], estimator[6], estimator[7], estimator[14]
    p = theta.size
    if mode != K.ICL:
        eye = np.eye(p)
        return K.BoundInputs(mode, kind, p1, p2, no_truth, 0.0, False, eye, np.ones(p), eye, np.zeros(p), 0.0, truth)
    theta_ub = scalars[THETA_UB]
    if not use_transport:
        eye = np.eye(p)
        return K.BoundInputs(mode, kind, p1, p2, theta, theta_ub, False, eye, np.ones(p), eye, np.zeros(p), 0.0, truth)
    allowance = scalars[FLOOR] + 8 * p * 2.220446049250313e-16 * (int(scalars[STEPS_TOTAL]) + 1) * scalars[PHI_NORM] * vartheta_bar
    decay_n = _power(decay, int(scalars[SINCE_SAMPLE]))
    return K.BoundInputs(mode, kind, p1, p2, theta, theta_ub, True, basis, decay_n, anchor, theta0, allowance, truth)


@jit
def _estimate(estimator, Y, z):  # type: ignore[no-untyped-def]
    """The estimator's step (:meth:`ICLEstimator.update` and ``_advance``) when the increment is accepted and the
    self-check passes: ``(done, sample due)``; ``done = False`` leaves everything as it was (Python's step)."""
    A, c, Y_ring, z_ring, _, _, _, _, theta, scalars, window, sample_steps, self_check, data_tolerance, _, theta_bar = estimator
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


@jit
def _filter(filt, estimator, u_nom):  # type: ignore[no-untyped-def]
    """:meth:`SafetyFilter.__call__` for a step its one-call path verifies: ``(usual, u, h, psi, y, theta_con, active)``;
    ``usual = False`` for anything else (an unusable estimate, an unverified or infeasible step: Python's step)."""
    prepare_args, mode = filt[0], filt[1]
    box_lower, box_upper, diameter, weight, lo, hi, backoff, linearisations, max_iter, active_tolerance = filt[8:18]
    theta, scalars = estimator[8], estimator[9]
    none = (False, u_nom, u_nom, u_nom, u_nom, u_nom, False)
    if mode == K.ICL and not (math.isfinite(np.sum(theta * theta)) and math.isfinite(scalars[THETA_UB]) and scalars[THETA_UB] >= 0.0):
        return none
    args = _bound_args(filt, estimator, theta)
    out = whole_step(args, box_lower, box_upper, diameter, prepare_args, Aim(u_nom, weight, lo, hi, max_iter), backoff.copy(), linearisations)
    if out is None:
        return none
    loop, h, psi, y, _ = out
    usual, verified, built, solves, u, _, problem, _ = loop
    if not (usual and verified):
        return none
    active = False
    if solves > 0 or built > 1:
        _, active = K.applied(u, lo, hi, u_nom, lo, hi, active_tolerance)
    return True, u, h, psi, y, problem[0], active


@jit
def _write_row(trace, row, values):  # type: ignore[no-untyped-def]
    """:meth:`Trace.record` of a feasible step (slack 0, not infeasible): ``values`` = ``(q, v, y, reference, u_nom, u, h,
    psi, theta_con, theta_hat, theta_ub, lambda_min, active)``."""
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
def advance(plant, nominal, control, filt, estimator, trace, row, i, n):  # type: ignore[no-untyped-def]
    """Up to ``n`` steps from trace row ``row`` and reference row ``i``: ``(done, code, z, u_last, start)``.

    ``done`` steps were completed here (rows ``row .. row + done - 1`` written); ``code`` says why it stopped
    (:data:`DONE` ... :data:`SAMPLE`); ``z`` is the data increment of step ``done`` for :data:`ESTIMATE` (its ``Y`` is
    in the dynamics' buffer); ``u_last`` the filter's last input; ``start`` the plant's time before the step of a
    :data:`PLANT` end."""
    p_model, p_data, p_qpos, p_qvel, p_ctrl, p_time, p_nefc, p_lo, p_hi, dt = plant
    n_qpos, n_qvel = nominal[2], nominal[3]
    lo = filt[12]
    fixed_theta, use_fixed = control[11], control[12]
    Y, hB, implicit, fixed_inertia, dofs = estimator[16], estimator[17], estimator[18], estimator[19], estimator[20]
    theta, scalars = estimator[8], estimator[9]
    Mbar, cbar, f_known, v_last = nominal[4], nominal[5], nominal[6], nominal[9]
    u_last = np.zeros(lo.size)
    z = np.zeros(Y.shape[0])
    for s in range(n):
        if p_time[0] == 0.0:  # (the plant's first step also reads MuJoCo's warnings: Python's)
            return s, REDO, z, u_last, 0.0
        q = p_qpos.copy()
        v = p_qvel.copy()
        # 1-2. the nominal model and input
        n_qpos[:] = q
        n_qvel[:] = v
        _nominal(nominal)
        u_nom, reference = _nominal_input(control, q, v, fixed_theta if use_fixed else theta, i + s, Mbar, cbar, f_known, v_last)
        if not math.isfinite(np.sum(u_nom * u_nom)):
            return s, REDO, z, u_last, 0.0
        # 3. the filter
        usual, u, h, psi, y, theta_con, active = _filter(filt, estimator, u_nom)
        if not usual:
            return s, REDO, z, u_last, 0.0
        u_last = u.copy()
        # 4. the plant
        applied = np.minimum(np.maximum(u, p_lo), p_hi)
        p_ctrl[:] = applied
        start = p_time[0]
        mj.step(p_model, p_data)
        if abs(p_time[0] - (start + dt)) > 0.5 * dt or p_nefc[0] != 0:
            return s, PLANT, z, u_last, start
        # 5. the estimator's data and step
        theta_before = theta.copy()
        theta_ub_before = scalars[THETA_UB]
        z = icl_increment(Y, Mbar, cbar, dt, v_last, p_qvel.copy(), implicit, dofs, hB, applied, f_known, fixed_inertia)
        done, sample = _estimate(estimator[:16], Y, z)
        # 6. the row
        _write_row(trace, row + s, (q, v, y, reference, u_nom, applied, h, psi, theta_con, theta_before, theta_ub_before,
                                    scalars[LAMBDA_MIN], active))
        if not done:
            return s, ESTIMATE, z, u_last, 0.0
        if sample:
            return s + 1, SAMPLE, z, u_last, 0.0
    return n, DONE, z, u_last, 0.0
