"""The rows of a fused table with chains (sites or bodies moved by hinges), MuJoCo's kinematics called from compiled code.

:func:`~iclsafe.dynamics._rows_kernels.affine_prepare` and ``affine_rows`` make a step's rows in one call each when
every coordinate is affine. With chains the rows at an input need the chains' points and Jacobians at the next
configuration ``q_1``, which only MuJoCo's kinematics give; :func:`chain_prepare` and :func:`chain_rows` call them
(:mod:`iclsafe.mujoco_calls`) and are otherwise the same steps as
:class:`~iclsafe.dynamics.euler_lagrange_rows._FusedStepRows` (its ``__init__`` and ``arrays_at``), in the same
order, so their rows equal its to the bit.  Both kinds are registered with the compiled row contract
(:mod:`iclsafe.rows.compiled`), whose entry points tell them apart by their named-tuple class, at compile time, for
the filter's one-call step.

``kin`` = ``(model, nominal data, its sources, scratch data, its qpos, its sources, chains, jacp)``: handles
(:func:`~iclsafe.mujoco_calls.handle`) of the nominal model and of its data at the last update and of a scratch
data, each data's ``site_xpos`` and ``xpos`` flattened (its "sources"), the chain table and a ``(3, nv)`` buffer.

Chain table (``chains``, int64, one row per chain set): set index, point kind (0 site, 1 body), its id, first
coordinate ``y0``, dimension ``k``, then the ``k`` world axes kept (0, 1, 2; unused entries -1).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .. import mujoco_calls as mj
from .._jit import inline_jit, jit
from ..rows.compiled import register_compiled_rows
from ._rows_kernels import (
    RowsAt, RowsPrepare, affine_prepare, affine_rows, all_prepare, all_rows, el_step, own_coordinates, own_state,
)


class ChainPrepare(NamedTuple):
    """:func:`chain_prepare`'s inputs: an affine table's (:class:`~iclsafe.dynamics._rows_kernels.RowsPrepare`) and
    ``kin`` (module docstring)."""

    rows: RowsPrepare
    kin: tuple  # type: ignore[type-arg]


class ChainRowsAt(NamedTuple):
    """:func:`chain_rows`' inputs after ``u``, for one step: an affine table's
    (:class:`~iclsafe.dynamics._rows_kernels.RowsAt`) and ``kin``."""

    rows: RowsAt
    kin: tuple  # type: ignore[type-arg]


@jit
def chain_points(model, data, sources, chains, jacp, ys, Js, with_jacobian):  # type: ignore[no-untyped-def]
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


@inline_jit
def chains_now(kin, buffers, q, v, dt):  # type: ignore[no-untyped-def]
    """Every chain's point and Jacobian at the nominal data's state (``buffers.ys``, ``buffers.Js``) and its point one
    Euler step back, at ``q - dt v`` (``buffers.ys_prev``; the scratch data's kinematics): ``kin`` as in the module
    docstring, ``buffers`` the table's :class:`~iclsafe.dynamics._rows_kernels.Coordinates`."""
    model, nominal, nominal_sources, scratch, scratch_qpos, scratch_sources, chains, jacp = kin
    chain_points(model, nominal, nominal_sources, chains, jacp, buffers.ys, buffers.Js, True)
    for j in range(q.size):
        scratch_qpos[j] = q[j] - dt * v[j]  # the previous configuration of the Euler step
    mj.kinematics(model, scratch)
    chain_points(model, scratch, scratch_sources, chains, jacp, buffers.ys_prev, buffers.Js, False)


@inline_jit
def chains_at(kin, coords, q, with_jacobian):  # type: ignore[no-untyped-def]
    """Every chain's point (``coords.ys1``) and, ``with_jacobian``, its Jacobian (``coords.Js1``) at the configuration
    ``q`` (the scratch data's kinematics)."""
    model, _, _, scratch, scratch_qpos, scratch_sources, chains, jacp = kin
    scratch_qpos[:] = q
    mj.kinematics(model, scratch)
    if with_jacobian:
        mj.com_pos(model, scratch)
    chain_points(model, scratch, scratch_sources, chains, jacp, coords.ys1, coords.Js1, with_jacobian)


@jit
def chain_prepare(prepare, theta_ref, deviation, deviation_norm, theta_lower):  # type: ignore[no-untyped-def]
    """``_FusedStepRows.__init__`` for a table with chains (``prepare``: :class:`ChainPrepare`): ``(h, psi, target, ys,
    at)`` (as :func:`~iclsafe.dynamics._rows_kernels.affine_prepare` gives them; ``at`` a :class:`ChainRowsAt`).
    ``ys`` holds the points at the state of the last update (every set's); the chains' Jacobians there are computed
    here, on the nominal data."""
    (table, buffers, shared), kin = prepare
    step = own_state(shared)
    chains_now(kin, buffers, step.q, step.v, step.dt)
    n = table.kind.size
    h, psi, target, ref = all_prepare(table, buffers, step, theta_ref, deviation, theta_lower, np.empty(n), np.empty(n))
    coords = own_coordinates(buffers)  # (once the chains' points are in)
    return h, psi, target, coords.ys, ChainRowsAt(RowsAt(step, ref, table, coords, h, target), kin)


@jit
def chain_rows(u, at):  # type: ignore[no-untyped-def]
    """``_FusedStepRows.arrays_at`` for a table with chains (``at``: :class:`ChainRowsAt`): the rows at ``u``, ``(a, phi,
    c, remainder, psi_next, phi_u, c_u)``; the chains' points and Jacobians at the next configuration from MuJoCo's
    kinematics there."""
    (step, ref, table, coords, h, target), kin = at
    reach = el_step(u, step, ref)
    chains_at(kin, coords, reach.q1, True)
    n, nv = table.kind.size, step.v.size
    return all_rows(u, step, ref, reach, table, coords, np.empty(n), np.empty((n, nv)), np.zeros(n), h, target)


# ------------------------------------- the compiled row contract (iclsafe.rows.compiled)
@jit
def el_rows_usable(prepare, theta_lower):  # type: ignore[no-untyped-def]
    """Whether the rows of ``prepare`` (either kind of table) can be built for a context whose parameters are at least
    ``theta_lower`` ``(p,)``: the Euler-Lagrange form's layout is ``theta = (s, d_1, ...)`` with ``s`` the scale of the
    inertia, which must keep a positive lower bound (:meth:`~iclsafe.dynamics.EulerLagrangeRowBuilder.prepare`
    refuses the context otherwise)."""
    return theta_lower[0] > 0.0


register_compiled_rows(RowsPrepare, RowsAt, affine_prepare, affine_rows, el_rows_usable)
register_compiled_rows(ChainPrepare, ChainRowsAt, chain_prepare, chain_rows, el_rows_usable)
