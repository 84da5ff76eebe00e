"""The rows of a fused table with chains (sites or bodies moved by hinges), MuJoCo's kinematics called from compiled code.

:func:`~iclsafe.dynamics._rows_kernels.affine_prepare` and ``affine_rows`` make a step's rows in one call each when
every coordinate is affine. With chains the rows at an input need the chains' points and Jacobians at the next
configuration ``q_1``, which only MuJoCo's kinematics give; :func:`chain_prepare` and :func:`chain_rows` call them
(:mod:`iclsafe.mujoco_calls`) and are otherwise the same steps as
:class:`~iclsafe.dynamics.euler_lagrange_rows._FusedStepRows` (its ``__init__`` and ``arrays_at``), in the same
order, so their rows equal its to the bit. :func:`prepare_rows` and :func:`rows_at` take either kind of table's
arguments (told apart by their length, at compile time) for the filter's one-call step.

``kin`` = ``(model, nominal data, its sources, scratch data, its qpos, its sources, chains, jacp)``: handles
(:func:`~iclsafe.mujoco_calls.handle`) of the nominal model and of its data at the last update and of a scratch
data, each data's ``site_xpos`` and ``xpos`` flattened (its "sources"), the chain table and a ``(3, nv)`` buffer.

Chain table (``chains``, int64, one row per chain set): set index, point kind (0 site, 1 body), its id, first
coordinate ``y0``, dimension ``k``, then the ``k`` world axes kept (0, 1, 2; unused entries -1).
"""

from __future__ import annotations

import numpy as np
from numba.extending import overload

from .. import mujoco_calls as mj
from .._jit import jit
from ._rows_kernels import affine_prepare, affine_rows, all_prepare, all_rows, el_step

AFFINE_PREPARE_ARGS = 23
"""``len`` of :meth:`~iclsafe.dynamics.RowBuilder.step_arguments` for a table without chains."""
AFFINE_ROWS_ARGS = 31
"""``len`` of the ``rows_args`` :func:`~iclsafe.dynamics._rows_kernels.affine_prepare` returns."""


@jit
def _chain_points(model, data, sources, chains, jacp, ys, Js, with_jacobian):  # type: ignore[no-untyped-def]
    """Every chain set's point (into ``ys``) and, ``with_jacobian``, its Jacobian rows (into ``Js``) at ``data``'s
    kinematics (``mj_kinematics``; ``mj_comPos`` too for the Jacobians); ``sources`` = ``data``'s ``site_xpos`` and
    ``xpos``, flattened."""
    for c in range(chains.shape[0]):
        kind, index, y0, k = chains[c, 1], chains[c, 2], chains[c, 3], chains[c, 4]
        position = sources[kind]
        if with_jacobian:
            if kind == 0:
                mj.jac_site(model, data, jacp, index)
            else:
                mj.jac_body(model, data, jacp, index)
        for r in range(k):
            axis = chains[c, 5 + r]
            ys[y0 + r] = position[3 * index + axis]
            if with_jacobian:
                Js[y0 + r, :] = jacp[axis, :]


@jit
def chain_prepare(prepare_args, theta_ref, deviation, theta_lower):  # type: ignore[no-untyped-def]
    """``_FusedStepRows.__init__`` for a table with chains: ``(h, psi, target, ys, rows_args)`` (as
    :func:`~iclsafe.dynamics._rows_kernels.affine_prepare` gives them). ``ys`` holds the points at the state of the
    last update (every set's); the chains' Jacobians there are computed here, on the nominal data."""
    (kind, params, set_table, ys, Js, ys_prev, lift, gamma_kind, gamma_gain, Mbar, cbar, f, q, v, B, fixed_inertia, dofs,
     implicit, dt, hinge_masks, slide_masks, ys1, Js1, kin) = prepare_args
    model, nominal, nominal_sources, scratch, scratch_qpos, scratch_sources, chains, jacp = kin
    _chain_points(model, nominal, nominal_sources, chains, jacp, ys, Js, True)
    q, v = q.copy(), v.copy()
    for j in range(q.size):
        scratch_qpos[j] = q[j] - dt * v[j]  # the previous configuration of the Euler step
    mj.kinematics(model, scratch)
    _chain_points(model, scratch, scratch_sources, chains, jacp, ys_prev, Js, False)
    n = kind.size
    h, psi, target, Mr_inv, K_u, a_b, N_ref, mu, dual_e = all_prepare(
        kind, params, set_table, ys, Js, ys_prev, np.empty(n), np.empty(n), lift, gamma_kind, gamma_gain, Mbar, cbar, f, v, B,
        fixed_inertia, dofs, implicit, dt, theta_ref, deviation, theta_lower,
    )
    ys, Js = ys.copy(), Js.copy()
    rows_args = (
        Mr_inv, K_u, a_b, N_ref, mu, dual_e, q, v, dt, Mbar, cbar, f, B, fixed_inertia, dofs, implicit, theta_ref, deviation,
        kind, params, set_table, hinge_masks, slide_masks, ys, Js, ys1, Js1, h, target, lift, kin, theta_ref[0],
    )
    return h, psi, target, ys, rows_args


@jit
def chain_rows(u, rows_args):  # type: ignore[no-untyped-def]
    """``_FusedStepRows.arrays_at`` for a table with chains: the rows at ``u``, ``(a, phi, c, remainder, psi_next,
    phi_u, c_u)``; the chains' points and Jacobians at the next configuration from MuJoCo's kinematics there."""
    (Mr_inv, K_u, a_b, N_ref, mu, dual_e, q, v, dt, Mbar, cbar, f, B, fixed_inertia, dofs, implicit, theta_ref, deviation,
     kind, params, set_table, hinge_masks, slide_masks, ys, Js, ys1, Js1, h, target, lift, kin, s_ref) = rows_args
    model, _, _, scratch, scratch_qpos, scratch_sources, chains, jacp = kin
    a0, q1, X, eta_M, eps_M, delta = el_step(u, K_u, a_b, q, v, dt, Mbar, cbar, Mr_inv, dofs, implicit, deviation, mu, dual_e, s_ref)
    scratch_qpos[:] = q1
    mj.kinematics(model, scratch)
    mj.com_pos(model, scratch)
    _chain_points(model, scratch, scratch_sources, chains, jacp, ys1, Js1, True)
    n, nv = kind.size, v.size
    return all_rows(
        u, a0, q, q1, X, eta_M, eps_M, delta, kind, params, set_table, hinge_masks, slide_masks, ys, Js, ys1, Js1,
        np.empty(n), np.empty((n, nv)), np.zeros(n), h, target, lift, B, K_u, Mbar, cbar, f, v, fixed_inertia, N_ref, Mr_inv,
        dofs, implicit, dt, theta_ref, deviation, dual_e,
    )


# --------------------------------------------- either kind of table, one name
def prepare_rows(prepare_args, theta_ref, deviation, theta_lower):  # type: ignore[no-untyped-def]
    """:func:`~iclsafe.dynamics._rows_kernels.affine_prepare` or :func:`chain_prepare`, by the arguments' kind."""
    if len(prepare_args) == AFFINE_PREPARE_ARGS:
        return affine_prepare(*prepare_args, theta_ref, deviation, theta_lower)
    return chain_prepare(prepare_args, theta_ref, deviation, theta_lower)


def rows_at(u, rows_args):  # type: ignore[no-untyped-def]
    """:func:`~iclsafe.dynamics._rows_kernels.affine_rows` or :func:`chain_rows`, by the arguments' kind."""
    if len(rows_args) == AFFINE_ROWS_ARGS:
        return affine_rows(u, *rows_args)
    return chain_rows(u, rows_args)


@overload(prepare_rows)
def _prepare_rows(prepare_args, theta_ref, deviation, theta_lower):  # type: ignore[no-untyped-def]
    if len(prepare_args) == AFFINE_PREPARE_ARGS:
        return lambda prepare_args, theta_ref, deviation, theta_lower: affine_prepare(*prepare_args, theta_ref, deviation, theta_lower)
    return lambda prepare_args, theta_ref, deviation, theta_lower: chain_prepare(prepare_args, theta_ref, deviation, theta_lower)


@overload(rows_at)
def _rows_at(u, rows_args):  # type: ignore[no-untyped-def]
    if len(rows_args) == AFFINE_ROWS_ARGS:
        return lambda u, rows_args: affine_rows(u, *rows_args)
    return lambda u, rows_args: chain_rows(u, rows_args)
