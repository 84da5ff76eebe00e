"""The vertex rows of a fused Euler-Lagrange table, compiled: every piece's and vertex's rows at an input in one call.

:class:`~iclsafe.dynamics.vertex_rows.VertexStepRows` bounds a step over a parameter box by the largest of the exact
rows of its vertex models plus the barrier's curvature between them (that module's docstring derives it). Written
with one Python call per vertex, each input it is asked about cost ~45 us a vertex, hundreds of times on each step the
mode's own rows find infeasible. Where the builder's sets are fused (every barrier, coordinate and class-K function
built in or called back, every chain with a reach bound: what :func:`~iclsafe.rows.compiled.prepare_rows` takes),
the same sums run here, one call per input:

- :func:`vertex_references` once per step: each vertex model's :class:`~iclsafe.dynamics._rows_kernels.Reference`
  (:func:`~iclsafe.dynamics._rows_kernels.el_prepare`), stacked (:class:`References`);
- :func:`vertex_groups` per input ``u``: for every vertex ``g`` (its piece's vertices contiguous, ``ends`` marks the
  pieces), the step under ``u`` (:func:`~iclsafe.dynamics._rows_kernels.el_step`, MuJoCo's kinematics at its next
  configuration for chains) and its rows (:func:`~iclsafe.dynamics._rows_kernels.all_rows`); each row's ``phi``
  term at the end of the vertex's box where it is largest; per piece the box ``[lo, hi]`` that holds every vertex's
  reach, the barrier's curvature bound about its centre for displacements of its half-width (local chain bounds:
  :func:`~iclsafe.barriers.coordinates.local_chain_bounds`), and ``rho = 2 (1 + lambda dt) / dt`` times it, added
  at each vertex's row scale.

``at`` is the fused step's :func:`~iclsafe.rows.compiled.prepare_rows` output, of either kind (affine
:class:`~iclsafe.dynamics._rows_kernels.RowsAt`, or :class:`~iclsafe.dynamics._chain_kernels.ChainRowsAt` with the
kinematics' handles); the two are told apart by their class at compile time (:func:`_points_at`, :func:`_rows_of`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba.extending import overload

from .. import mujoco_calls as mj
from .._jit import inline_jit, jit
from .._linalg import mv
from ..barriers.coordinates import affine_bound, local_chain_bounds
from ._chain_kernels import ChainRowsAt, chains_at
from ._rows_kernels import Reference, all_rows, el_prepare, el_step, set_curvature


class References(NamedTuple):
    """The :class:`~iclsafe.dynamics._rows_kernels.Reference` steps of ``G`` vertex models, each field stacked along a
    first axis of length ``G``: ``theta_ref``, ``deviation`` ``(G, p)``, ``Mr_inv`` ``(G, nv, nv)``, ``K`` ``(G, nv,
    m)``, ``a_b`` ``(G, nv)``, ``N_ref`` ``(G, nv, nv)``, ``mu`` ``(G,)``, ``dual_e`` ``(G, nv)``."""

    theta_ref: np.ndarray
    deviation: np.ndarray
    Mr_inv: np.ndarray
    K: np.ndarray
    a_b: np.ndarray
    N_ref: np.ndarray
    mu: np.ndarray
    dual_e: np.ndarray


def _rows_of(at):  # type: ignore[no-untyped-def]
    """The affine part (:class:`~iclsafe.dynamics._rows_kernels.RowsAt`) of either kind of ``at``."""
    return at.rows if isinstance(at, ChainRowsAt) else at


@overload(_rows_of)
def _rows_of_compiled(at):  # type: ignore[no-untyped-def]
    if getattr(at, "instance_class", None) is ChainRowsAt:
        return lambda at: at.rows
    return lambda at: at


def _points_at(at, q, with_jacobian):  # type: ignore[no-untyped-def]
    """For a table with chains, MuJoCo's kinematics at the configuration ``q`` ``(nv,)`` on the scratch data (and
    ``mj_comPos`` for the Jacobians), and the chains' points and Jacobians into the coordinates' ``ys1``, ``Js1``;
    nothing for an affine table."""
    if isinstance(at, ChainRowsAt):
        _chain_points_at(at, q, with_jacobian)


@overload(_points_at)
def _points_at_compiled(at, q, with_jacobian):  # type: ignore[no-untyped-def]
    if getattr(at, "instance_class", None) is ChainRowsAt:
        return lambda at, q, with_jacobian: _chain_points_at(at, q, with_jacobian)
    return lambda at, q, with_jacobian: None


@jit
def _chain_points_at(at, q, with_jacobian):  # type: ignore[no-untyped-def]
    rows, kin = at
    chains_at(kin, rows.coords, q, with_jacobian)


def _local_bounds(at, s, w):  # type: ignore[no-untyped-def]
    """``(d_1, d_2)`` of chain set ``s`` about the configuration of the last :func:`_points_at` for joint
    displacements of at most ``w`` (:func:`~iclsafe.barriers.coordinates.local_chain_bounds`; the point's full
    Jacobian from MuJoCo there); ``(0, 0)`` for a table without chains (never asked)."""
    if isinstance(at, ChainRowsAt):
        return _chain_local_bounds(at, s, w)
    return 0.0, 0.0


@overload(_local_bounds)
def _local_bounds_compiled(at, s, w):  # type: ignore[no-untyped-def]
    if getattr(at, "instance_class", None) is ChainRowsAt:
        return lambda at, s, w: _chain_local_bounds(at, s, w)
    return lambda at, s, w: (0.0, 0.0)


@jit
def _chain_local_bounds(at, s, w):  # type: ignore[no-untyped-def]
    rows, kin = at
    model, _, _, scratch, _, _, chains, jacp = kin
    table = rows.table
    for c in range(chains.shape[0]):
        if chains[c, 0] == s:
            if chains[c, 1] == 0:
                mj.jac_site(model, scratch, jacp, chains[c, 2])
            else:
                mj.jac_body(model, scratch, jacp, chains[c, 2])
            return local_chain_bounds(jacp, table.set_table[s, 6], table.hinge_masks[s], table.slide_masks[s], w)
    return 0.0, 0.0


@jit
def vertex_references(at, theta_ref, deviation, theta_lower):  # type: ignore[no-untyped-def]
    """Each vertex model's reference step (:func:`~iclsafe.dynamics._rows_kernels.el_prepare`) for the step of ``at``:
    the contexts' ``theta_ref``, ``deviation``, ``theta_lower`` are the rows of ``(G, p)`` arrays; :class:`References`."""
    model = _rows_of(at).model
    G = theta_ref.shape[0]
    nv, m = model.v.size, model.B.shape[1]
    Mr_inv, K, a_b = np.empty((G, nv, nv)), np.empty((G, nv, m)), np.empty((G, nv))
    N_ref, mu, dual_e = np.empty((G, nv, nv)), np.empty(G), np.empty((G, nv))
    for g in range(G):
        ref = el_prepare(model, theta_ref[g], deviation[g], theta_lower[g])
        Mr_inv[g], K[g], a_b[g], N_ref[g], mu[g], dual_e[g] = ref.Mr_inv, ref.K, ref.a_b, ref.N_ref, ref.mu, ref.dual_e
    return References(theta_ref, deviation, Mr_inv, K, a_b, N_ref, mu, dual_e)


@inline_jit
def _vertex_row(u, at, ref, g, out, work):  # type: ignore[no-untyped-def]
    """Vertex ``g``'s rows at ``u`` (its :class:`~iclsafe.dynamics._rows_kernels.Reference` ``ref``) into row ``g`` of
    :func:`vertex_groups`' outputs ``out`` = ``(value, a, c_u, remainder, psi_next)``, before the curvature between the
    vertices; the :class:`Reach` of its step. ``work`` = ``(h1, grad1, curvature, theta)``: buffers, ``theta`` ``(p,)``."""
    value, a, c_u, remainder, psi_next = out
    h1, grad1, curvature, theta = work
    rows = _rows_of(at)
    model = rows.model
    reach = el_step(u, model, ref)
    _points_at(at, reach.q1, True)
    r = all_rows(u, model, ref, reach, rows.table, rows.coords, h1, grad1, curvature, rows.h, rows.target)
    m, p = u.size, theta.size
    for i in range(rows.h.size):
        for k in range(p):  # the end of the vertex's box where the row's phi term is largest
            theta[k] = ref.theta_ref[k] + ref.deviation[k] if r.phi[i, k] > 0.0 else ref.theta_ref[k] - ref.deviation[k]
        linear, worst = 0.0, 0.0
        for k in range(m):
            linear += r.a[i, k] * u[k]
        for k in range(p):
            worst += r.phi[i, k] * theta[k]
        value[g, i] = linear + worst + r.c[i]
        for l in range(m):
            slope = 0.0
            for k in range(p):
                slope += r.phi_u[i, k, l] * theta[k]
            c_u[g, i, l] = r.c_u[i, l] + slope
            a[g, i, l] = r.a[i, l]
        remainder[g, i], psi_next[g, i] = r.remainder[i], r.psi_next[i]
    return reach


@inline_jit
def _curvature_between(at, centre, half, out):  # type: ignore[no-untyped-def]
    """Every barrier's curvature bound about the configuration ``centre`` for joint displacements of at most ``half``
    ``(nv,)`` each, into ``out`` ``(n,)``: at the point there (MuJoCo's kinematics for chains, exact for affine
    sets), with the chains' local bounds (:func:`~iclsafe.barriers.coordinates.local_chain_bounds`)."""
    rows = _rows_of(at)
    model, table, coords = rows.model, rows.table, rows.coords
    set_table = table.set_table
    _points_at(at, centre, True)
    for s in range(set_table.shape[0]):
        r0, r1, y0, dim = int(set_table[s, 0]), int(set_table[s, 1]), int(set_table[s, 2]), int(set_table[s, 3])
        if set_table[s, 5] > 0.5:
            y1 = coords.ys1[y0 : y0 + dim].copy()  # the point at the centre (its kinematics above)
            d1, d2 = _local_bounds(at, s, half)
        else:
            J = np.ascontiguousarray(coords.Js[y0 : y0 + dim])
            y1 = coords.ys[y0 : y0 + dim] + mv(J, centre - model.q)  # affine: exact
            d1, d2 = affine_bound(J, half), 0.0
        set_curvature(table.kind[r0:r1], table.params[r0:r1], y1, d1, d2, out[r0:r1])


@jit
def vertex_groups(u, at, refs, ends, scales, psi_scale):  # type: ignore[no-untyped-def]
    """Every vertex's row at the input ``u`` ``(m,)`` with the curvature between its piece's vertices added
    (module docstring): ``(value, a, c_u, remainder, psi_next)`` of shapes ``(G, n)``, ``(G, n, m)``, ``(G, n, m)``,
    ``(G, n)``, ``(G, n)``; ``value`` the row's bound at ``u`` (``a^T u + phi^T theta* + c``, ``theta*`` the end of the
    vertex's box where ``phi`` is largest) and ``c_u`` its slope in ``u`` through ``phi_u``.

    Args:
        refs: The vertex models' :class:`References` (:func:`vertex_references`), the vertices of piece ``j`` at
            ``ends[j]`` .. ``ends[j + 1] - 1``.
        scales: ``(G,)`` each vertex's row scale at the top of its box (what its row is ``psi' - target`` times).
        psi_scale: ``(n,)`` ``(1 + lambda dt) / dt`` per row: ``psi`` per unit of the barrier at the next configuration.
    """
    nv = _rows_of(at).model.v.size
    G, n, m, p = refs.mu.size, psi_scale.size, u.size, refs.theta_ref.shape[1]
    value, a, c_u = np.empty((G, n)), np.empty((G, n, m)), np.empty((G, n, m))
    remainder, psi_next = np.empty((G, n)), np.empty((G, n))
    h1, grad1, curvature, theta = np.empty(n), np.empty((n, nv)), np.zeros(n), np.empty(p)
    lo, hi, bound = np.empty(nv), np.empty(nv), np.empty(n)
    for j in range(ends.size - 1):
        for g in range(ends[j], ends[j + 1]):
            ref = Reference(refs.theta_ref[g], refs.deviation[g], refs.Mr_inv[g], refs.K[g], refs.a_b[g], refs.N_ref[g], refs.mu[g],
                            refs.dual_e[g])
            reach = _vertex_row(u, at, ref, g, (value, a, c_u, remainder, psi_next), (h1, grad1, curvature, theta))
            first = g == ends[j]
            for k in range(nv):  # the box that holds every vertex's reach
                low, high = reach.q1[k] - reach.delta[k], reach.q1[k] + reach.delta[k]
                lo[k], hi[k] = (low, high) if first else (min(lo[k], low), max(hi[k], high))
        _curvature_between(at, 0.5 * (lo + hi), 0.5 * (hi - lo), bound)
        for g in range(ends[j], ends[j + 1]):
            for i in range(n):
                rho = 2.0 * psi_scale[i] * bound[i]
                value[g, i] += scales[g] * rho
                remainder[g, i] += scales[g] * rho
    return value, a, c_u, remainder, psi_next
