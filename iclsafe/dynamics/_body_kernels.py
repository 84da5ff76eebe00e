"""A body's regressor and its inertia per parameter as compiled kernels, MuJoCo's Jacobians called from compiled code
(the mathematics is :mod:`iclsafe.dynamics.body_inertia`'s module docstring; its :class:`BodyRegressor` calls these).

- :func:`body_regressor` ``(model, data, body, sources, qacc, work)``: ``Y_b(q, v, qacc)`` ``(nv, 10)``;
- :func:`body_terms` ``(model, data, body, sources, work)``: ``(M, c)``, one ``(nv, nv)`` inertia per parameter
  ``(10, nv, nv)`` and the bias ``c = Y_b(q, v, 0)`` ``(nv, 10)``.

``model``, ``data``: handles (:func:`~iclsafe.mujoco_calls.handle`), ``data`` at the state of interest after
``mj_fwdPosition`` and ``mj_fwdVelocity``. ``sources`` = :class:`BodySources` (views of that data's and model's
arrays); ``work`` = :class:`JacobianWork` (buffers, overwritten).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .. import mujoco_calls as mj
from .._jit import jit
from .._linalg import mm, mv


class BodySources(NamedTuple):
    """What the kernels read of one ``MjData`` and its model: ``xpos`` ``(nbody, 3)``, ``xmat`` ``(nbody, 9)``,
    ``qvel`` ``(nv,)`` and the model's ``gravity`` ``(3,)`` [m/s^2] (views, read at each call)."""

    xpos: np.ndarray
    xmat: np.ndarray
    qvel: np.ndarray
    gravity: np.ndarray


class JacobianWork(NamedTuple):
    """Buffers for MuJoCo's Jacobians ``(3, nv)`` each: ``jacp``, ``jacr`` and their time derivatives."""

    jacp: np.ndarray
    jacr: np.ndarray
    jacp_dot: np.ndarray
    jacr_dot: np.ndarray


def jacobian_work(nv: int) -> JacobianWork:
    """Zeroed :class:`JacobianWork` for ``nv`` dofs."""
    return JacobianWork(*(np.zeros((3, nv)) for _ in range(4)))


_INERTIA_INDEX = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))  # Ixx Iyy Izz Ixy Ixz Iyz


@jit
def _skew(x):  # type: ignore[no-untyped-def]
    """``S(x)`` ``(3, 3)``: ``S(x) y = x cross y``."""
    out = np.zeros((3, 3))
    out[0, 1], out[0, 2], out[1, 2] = -x[2], x[1], -x[0]
    out[1, 0], out[2, 0], out[2, 1] = x[2], -x[1], x[0]
    return out


@jit
def _jacobians(model, data, body, sources, work):  # type: ignore[no-untyped-def]
    """The body origin's Jacobians and their time derivatives into ``work``; its rotation ``R`` ``(3, 3)``."""
    point = sources.xpos[body].copy()
    mj.jac_body_full(model, data, work.jacp, work.jacr, body)
    mj.jac_dot_full(model, data, work.jacp_dot, work.jacr_dot, point, body)
    return sources.xmat[body].copy().reshape(3, 3)


@jit
def _regressor(R, work, v, qacc, gravity):  # type: ignore[no-untyped-def]
    """``Y_b`` ``(nv, 10)`` from the Jacobians in ``work``, the rotation ``R``, the velocity ``v`` and acceleration ``qacc``
    ``(nv,)`` and ``gravity`` ``(3,)``: the wrench ``f = A_f pi``, ``n = A_n pi`` in the body frame mapped to joint
    forces."""
    jacp, jacr, jacp_dot, jacr_dot = work
    R_T = R.T.copy()
    omega = mv(R_T, mv(jacr, v))
    alpha = mv(R_T, mv(jacr, qacc) + mv(jacr_dot, v))
    accel = mv(R_T, mv(jacp, qacc) + mv(jacp_dot, v) - gravity)
    force = np.zeros((3, 10))
    torque = np.zeros((3, 10))
    force[:, 0] = accel
    W = _skew(omega)
    force[:, 1:4] = _skew(alpha) + mm(W, W)  # alpha x e_i + omega x (omega x e_i), column i
    torque[:, 1:4] = -_skew(accel)  # e_i x accel
    for col in range(6):
        i, j = _INERTIA_INDEX[col]
        basis = np.zeros((3, 3))
        basis[i, j] = 1.0
        basis[j, i] = 1.0
        torque[:, 4 + col] = mv(basis, alpha) + mv(W, mv(basis, omega))
    return mm(jacp.T.copy(), mm(R, force)) + mm(jacr.T.copy(), mm(R, torque))


@jit
def body_regressor(model, data, body, sources, qacc, work):  # type: ignore[no-untyped-def]
    """``Y_b(q, v, qacc)`` ``(nv, 10)`` of body ``body`` (module docstring)."""
    R = _jacobians(model, data, body, sources, work)
    return _regressor(R, work, sources.qvel, qacc, sources.gravity)


@jit
def body_terms(model, data, body, sources, work):  # type: ignore[no-untyped-def]
    """``(M, c)`` of body ``body``: ``M`` ``(10, nv, nv)`` one inertia per parameter of ``pi``
    (``M_b(pi) = m P^T P + G^T S(h) P + P^T S(h)^T G + G^T I_o G``, ``P = R^T J_p``, ``G = R^T J_r``) and
    ``c = Y_b(q, v, 0)`` ``(nv, 10)``."""
    R = _jacobians(model, data, body, sources, work)
    nv = work.jacp.shape[1]
    c = _regressor(R, work, sources.qvel, np.zeros(nv), sources.gravity)
    R_T = R.T.copy()
    P, G = mm(R_T, work.jacp), mm(R_T, work.jacr)
    P_T, G_T = P.T.copy(), G.T.copy()
    M = np.empty((10, nv, nv))
    M[0] = mm(P_T, P)
    for i in range(3):
        cross = np.zeros((3, 3))  # S(e_i)
        cross[(i + 1) % 3, (i + 2) % 3] = -1.0
        cross[(i + 2) % 3, (i + 1) % 3] = 1.0
        half = mm(mm(G_T, cross), P)
        M[1 + i] = half + half.T
    for col in range(6):
        i, j = _INERTIA_INDEX[col]
        outer = np.outer(G[i], G[j])
        if i != j:
            M[4 + col] = outer + outer.T
        else:
            M[4 + col] = outer
    return M, c


MASS, MASS_COM, FULL = 0, 1, 2
"""The options of :data:`~iclsafe.dynamics.body_inertia.OPTIONS` as the kernels read them (a body table's column 1)."""


@jit
def inertia_terms(model, data, sources, work, bodies, known, M_theta, C_theta, M_known, c_known):  # type: ignore[no-untyped-def]
    """The declared bodies' inertia and bias per unknown into ``M_theta[:dim]`` ``(dim, nv, nv)`` and the columns
    ``C_theta[:, :dim]``, their known part (the model's ``I_o`` of the ``"mass+com"`` bodies) added to ``M_known``
    ``(nv, nv)`` and ``c_known`` ``(nv,)`` (:meth:`~iclsafe.dynamics.BodyRegressor.inertia_terms`). ``bodies``: int64
    ``(b, 3)``, per body its id, option (:data:`MASS`, :data:`MASS_COM`, :data:`FULL`) and first column; ``known``
    ``(b, 10)`` the model's ``pi`` of each."""
    nv = M_known.shape[0]
    for r in range(bodies.shape[0]):
        body, option, col = bodies[r, 0], bodies[r, 1], bodies[r, 2]
        M, c = body_terms(model, data, body, sources, work)
        pi0 = known[r]
        if option == FULL:
            for k in range(10):
                M_theta[col + k] = M[k]
                C_theta[:, col + k] = c[:, k]
        elif option == MASS_COM:
            for k in range(4):
                M_theta[col + k] = M[k]
                C_theta[:, col + k] = c[:, k]
            for k in range(4, 10):
                M_known += pi0[k] * M[k]
                c_known += pi0[k] * c[:, k]
        else:
            M_theta[col] = 0.0
            for i in range(nv):
                C_theta[i, col] = 0.0
            for k in range(10):
                direction = pi0[k] / pi0[0]
                M_theta[col] += direction * M[k]
                C_theta[:, col] += direction * c[:, k]


class RigidUpdate(NamedTuple):
    """What :func:`rigid_update` reads and writes (:class:`~iclsafe.dynamics.RigidBodyDynamics`' own arrays): the
    nominal model and data handles, the data's :class:`BodySources`, the :class:`JacobianWork`, the body table and
    ``known`` (:func:`inertia_terms`), ``reference`` ``(dim,)`` (the declared bodies' parameters in the nominal copy),
    the uncertain dofs (int64 ``(k,)``), the velocity ``v`` ``(nv,)`` of the update, the outputs ``M_f``, ``M_theta``,
    ``C_theta``, ``f_0``, the ``fixed_inertia`` ``(nv, nv)`` and the data's ``qfrc_passive``, ``qfrc_bias`` ``(nv,)``."""

    model: int
    data: int
    sources: BodySources
    work: JacobianWork
    bodies: np.ndarray
    known: np.ndarray
    reference: np.ndarray
    dofs: np.ndarray
    v: np.ndarray
    M_f: np.ndarray
    M_theta: np.ndarray
    C_theta: np.ndarray
    f_0: np.ndarray
    fixed_inertia: np.ndarray
    qfrc_passive: np.ndarray
    qfrc_bias: np.ndarray


@jit
def rigid_update(args):  # type: ignore[no-untyped-def]
    """The rigid-body form at the state in the nominal data (its ``qpos``, ``qvel`` written): MuJoCo's position and
    velocity stages and mass matrix, then ``M_f = fullM - sum_j reference_j M_j + fixed_inertia``, the ``M_j`` and
    ``C_j`` of every unknown (a damping's column of ``C`` is its joint's velocity) and ``f_0 = qfrc_passive - qfrc_bias +
    C_body reference`` (the servos' part is added by the caller)."""
    model, data = args.model, args.data
    M_f, M_theta, C_theta, reference = args.M_f, args.M_theta, args.C_theta, args.reference
    mj.fwd_position(model, data)
    mj.fwd_velocity(model, data)
    mj.full_m(model, data, M_f)
    nv, nb = M_f.shape[0], reference.size
    inertia_terms(model, data, args.sources, args.work, args.bodies, args.known, M_theta, C_theta, np.zeros((nv, nv)), np.zeros(nv))
    for k in range(args.dofs.size):
        dof = args.dofs[k]
        C_theta[dof, nb + k] = args.v[dof]
    for j in range(nb):
        M_f -= reference[j] * M_theta[j]
    M_f += args.fixed_inertia
    f_0 = args.f_0
    for i in range(nv):
        acc = args.qfrc_passive[i] - args.qfrc_bias[i]
        for j in range(nb):
            acc += C_theta[i, j] * reference[j]
        f_0[i] = acc


@jit
def rigid_inverse_dynamics(M_f, M_theta, C_theta, f_0, B_pinv, theta, command):  # type: ignore[no-untyped-def]
    """``u = B^+ (M_e(theta) qddot + C theta - f_0)`` ``(m,)``: the input whose Euler step realises ``qddot = command``
    ``(nv,)`` at the parameters ``theta`` ``(p,)`` (``M_e(theta) = M_f + sum_j theta_j M_j``)."""
    nv = f_0.size
    force = mv(M_f, command)
    for j in range(theta.size):
        t = theta[j]
        for a in range(nv):
            s = 0.0
            for b in range(nv):
                s += M_theta[j, a, b] * command[b]
            force[a] += t * s + C_theta[a, j] * t
    for a in range(nv):
        force[a] -= f_0[a]
    return mv(B_pinv, force)


@jit
def rigid_increment(M_f, M_theta, C_theta, f_0, B, dt, v, v_next, u, Y):  # type: ignore[no-untyped-def]
    """One step's ICL data, exact for MuJoCo's Euler step: ``Y_k = [M_j dv + dt C_j]_j`` into ``Y`` ``(nv, p)`` and
    ``z_k = dt (B u + f_0) - M_f dv`` ``(nv,)`` returned, ``dv = v_next - v``."""
    nv, p = f_0.size, Y.shape[1]
    dv = v_next - v
    for j in range(p):
        for a in range(nv):
            s = 0.0
            for b in range(nv):
                s += M_theta[j, a, b] * dv[b]
            Y[a, j] = s + dt * C_theta[a, j]
    Bu = mv(B, u)
    Mdv = mv(M_f, dv)
    z = np.empty(nv)
    for a in range(nv):
        z[a] = dt * (Bu[a] + f_0[a]) - Mdv[a]
    return z
