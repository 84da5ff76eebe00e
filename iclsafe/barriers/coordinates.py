"""Coordinate maps ``y = y(q)`` that MuJoCo-model barriers are written in.

A barrier ``h(y)`` on a MuJoCo model needs, at every step, the point ``y``, its Jacobian
``J = dy/dq`` and its time derivative ``Jdot`` along the current velocity, so that
``hdot = dh^T J qdot`` and ``hddot = dh^T (J qddot + Jdot qdot) + (J qdot)^T d2h (J qdot)``.
They are evaluated on the controller's *nominal* model (kinematics do not depend on the
unknown mass or damping).

The discrete-step rows also need bounds on how ``y`` moves over one physics step, when
the joints move by ``delta`` along the straight line ``q(tau) = q_k + tau delta``,
``tau in [0, 1]`` (MuJoCo's semi-implicit Euler step for hinge and slide joints):
:meth:`Coordinates.kinematic_bounds` gives ``d_n >= ||d^n y / d tau^n||``, n = 1, 2, 3.

**Affine coordinates** (joint positions, or a point moved only by slide joints):
``y = y_0 + J q`` with constant ``J``, so ``d_1 = ||J delta||`` and ``d_2 = d_3 = 0``.

**A point on a kinematic chain with hinges.** With the product of exponentials at ``q_k``,
``x(tau) = exp(tau delta_1 Xi_1) ... exp(tau delta_n Xi_n) x_k`` (``Xi_j`` the joint twists at
``q_k``, root to tip). Measure points from ``x_k`` with the norm ``||(x, w)|| = ||x|| + rho |w|``
on homogeneous coordinates, ``rho >= R``, ``R`` the largest distance from ``x_k`` to a hinge
axis of the chain. Then a hinge twist has operator norm ``nu_j <= 1`` and a slide twist
``nu_j = 1/rho``, each exponential at most ``exp(tau |delta_j| nu_j)``, and the multinomial
expansion of the derivatives of the product gives, with ``Lambda = sum_j |delta_j| nu_j``,

.. math::  \\|x^{(n)}(\\tau)\\| \\le \\rho\\,\\Lambda^n e^{\\tau\\Lambda}, \\qquad n \\ge 1,

(``||x_k||`` in this norm is ``rho``). ``d_n`` takes the smallest of this bound over a few
``rho >= R``. Only joints on the path from the world to the point's body move it.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import mujoco
import numpy as np
from numpy.typing import NDArray

from .._jit import jit

_AXES = {"x": 0, "y": 1, "z": 2}
_HINGE = int(mujoco.mjtJoint.mjJNT_HINGE)
_SLIDE = int(mujoco.mjtJoint.mjJNT_SLIDE)


class Coordinates(ABC):
    """A smooth map from the configuration ``q`` of a MuJoCo model to ``y in R^k``.

    Call :meth:`bind` once with the model, then :meth:`evaluate` every step with
    data whose position- and velocity-dependent quantities are up to date
    (``mj_fwdPosition`` and ``mj_fwdVelocity`` or ``mj_forward``).

    Attributes:
        dim: ``k``.
        affine: ``y`` is affine in ``q`` (constant ``J``; set by :meth:`bind`).
    """

    dim: int
    affine: bool = False

    @abstractmethod
    def bind(self, model: mujoco.MjModel) -> None:
        """Resolve names to ids; raise :class:`~iclsafe.exceptions.ModelError` if they do not exist."""

    @abstractmethod
    def evaluate(
        self, model: mujoco.MjModel, data: mujoco.MjData
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``(y, J, Jdot)`` with shapes ``(k,)``, ``(k, nv)``, ``(k, nv)`` (``Jdot`` along ``data.qvel``).

        The arrays may be buffers owned by this object, valid until the next call.
        """

    def position(self, model: mujoco.MjModel, data: mujoco.MjData) -> NDArray[np.float64]:
        """``y`` alone, shape ``(k,)``, for data whose positions are up to date (``mj_kinematics``)."""
        return self.evaluate(model, data)[0]

    def position_jacobian(self, model: mujoco.MjModel, data: mujoco.MjData) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(y, J)``, shapes ``(k,)`` and ``(k, nv)``, for data after ``mj_kinematics`` and ``mj_comPos``
        (no velocity-dependent quantity is needed or used)."""
        y, J, _ = self.evaluate(model, data)
        return y, J

    @abstractmethod
    def kinematic_bounds(
        self, model: mujoco.MjModel, data: mujoco.MjData, delta: NDArray[np.float64], *, over_step: bool = True
    ) -> tuple[float, float, float]:
        """``(d_1, d_2, d_3)`` bounding ``||d^n y/dtau^n||`` on ``q_k + tau delta'``, ``|delta'| <= delta``.

        Args:
            delta: Bound on each joint's displacement over the step, shape ``(nv,)`` (``>= 0``).
            over_step: The bounds hold for every ``tau in [0, 1]``; ``False``: at ``tau = 0`` only.
        """

    @abstractmethod
    def describe(self) -> str:
        """Short label for messages and recordings."""

    def share_key(self) -> object:
        """Coordinates with equal keys evaluate to the same ``(y, J, Jdot)`` on one model, so one
        evaluation per state is shared between them (the controller and the barrier rows of a
        site, say). Default: this object only."""
        return id(self)


@jit
def affine_bound(J, delta):  # type: ignore[no-untyped-def]
    """``sum_j ||J[:, j]|| delta_j``: how far an affine point ``y = y_0 + J q`` moves over ``|delta'| <= delta``
    (a dof that does not move ``y`` counts 0, even with ``delta_j = inf``)."""
    out = 0.0
    for j in range(J.shape[1]):
        norm = 0.0
        for i in range(J.shape[0]):
            norm += J[i, j] * J[i, j]
        if norm > 0.0 and delta[j] != 0.0:
            out += math.sqrt(norm) * delta[j]
    return out


@jit
def chain_bounds(reach, hinge, slide, delta, over_step):  # type: ignore[no-untyped-def]
    """``(d_1, d_2, d_3)`` of a point on a chain (module docstring): ``rho Lambda^n e^Lambda`` (``e^0 = 1``
    without ``over_step``: the derivatives at the start of the step), the least over ``rho`` in
    ``{R, R + S, 10 (R + S)}``, ``R = reach``, ``S`` the slide displacement; ``hinge``/``slide`` mask the
    chain's dofs, ``delta`` bounds every joint's displacement."""
    omega = 0.0
    side = 0.0
    for j in range(delta.size):
        if hinge[j]:
            omega += delta[j]
        if slide[j]:
            side += delta[j]
    best1, best2, best3 = math.inf, math.inf, math.inf
    for rho in (reach, reach + side, 10.0 * (reach + side)):
        if rho <= 0.0:
            if side > 0.0:
                continue
            return 0.0, 0.0, 0.0  # the point lies on every hinge axis and no slide moves it
        lam = omega + side / rho
        grow = math.exp(lam) if over_step else 1.0
        best1 = min(best1, rho * lam * grow)
        best2 = min(best2, rho * lam * lam * grow)
        best3 = min(best3, rho * lam * lam * lam * grow)
    return best1, best2, best3


@jit
def local_chain_bounds(jacp, reach, hinge, slide, delta):  # type: ignore[no-untyped-def]
    """``(d_1, d_2)`` of a point on a chain over ``q + tau delta'``, ``|delta'| <= delta``, ``tau in [0, 1]``, from the
    point's distance to each hinge axis at ``q`` (``r_j = ||jacp[:, j]||``, ``jacp`` the point's full ``(3, nv)``
    translational Jacobian there), each of the two the smaller of this and :func:`chain_bounds`'s.

    For hinges, ``dy/dq_j = w_j x (y - p_j)`` has norm ``r_j``, and ``d^2 y / dq_i dq_j`` is ``w_i x (w_j x (y - p_j))``
    for ``i`` before ``j`` on the chain (dof order), of norm at most ``r_j``: the later joint's distance. Along the
    segment the point moves relative to any axis by at most :func:`chain_bounds`'s ``d_1`` (the same bound holds for
    every part of the chain), so ``r_j <= r_j(q) + d_1``. A slide moves the point by ``|delta_j|`` and pairs with a
    hinge at most once each way. Then ``d_1 <= sum_j (r_j + d_1) delta_j (+ slides)`` and
    ``d_2 <= sum_{i,j} delta_i delta_j (r_later + d_1) + 2 (sum_hinges delta)(sum_slides delta)``: far below the
    reach-based bounds where the joints that move most barely move the point (a wrist about an axis through it)."""
    g1, g2, _ = chain_bounds(reach, hinge, slide, delta, True)
    d1 = 0.0
    d2 = 0.0
    hinges = 0.0
    slides = 0.0
    for j in range(delta.size):
        if delta[j] == 0.0:
            continue
        if hinge[j]:
            r = math.sqrt(jacp[0, j] * jacp[0, j] + jacp[1, j] * jacp[1, j] + jacp[2, j] * jacp[2, j]) + g1
            d1 += r * delta[j]
            d2 += r * delta[j] * (delta[j] + 2.0 * hinges)
            hinges += delta[j]
        elif slide[j]:
            d1 += delta[j]
            slides += delta[j]
    d2 += 2.0 * hinges * slides
    return min(d1, g1), min(d2, g2)


class PointOnChain(Coordinates):
    """Shared machinery of a world point carried by a body (a site, a body origin), some world axes kept.

    Subclasses resolve the point in :meth:`bind` (setting ``_body_id``) and return its
    world position from :meth:`_position`.
    """

    def __init__(self, axes: str) -> None:
        from ..exceptions import ConfigurationError

        if not axes or any(a not in _AXES for a in axes) or len(set(axes)) != len(axes):
            raise ConfigurationError(f"axes must be distinct letters from 'xyz', got {axes!r}")
        self.axes = axes
        self.dim = len(axes)
        rows = [_AXES[a] for a in axes]
        step = rows[1] - rows[0] if len(rows) > 1 else 1
        if step > 0 and rows == list(range(rows[0], rows[-1] + 1, step)):
            self._rows: slice | NDArray[np.int_] = slice(rows[0], rows[-1] + 1, step)  # a view, no copy
        else:
            self._rows = np.array(rows)
        self._body_id = -1

    @abstractmethod
    def _position(self, data: mujoco.MjData) -> NDArray[np.float64]:
        """World position of the point, shape ``(3,)`` (a view of ``data``)."""

    @abstractmethod
    def _jacobian(self, model: mujoco.MjModel, data: mujoco.MjData, jacp: NDArray[np.float64]) -> None:
        """Write the point's translational Jacobian into ``jacp`` ``(3, nv)``."""

    def _bind_chain(self, model: mujoco.MjModel) -> None:
        joints: list[int] = []
        body = self._body_id
        while body > 0:
            start, count = int(model.body_jntadr[body]), int(model.body_jntnum[body])
            joints.extend(range(start, start + count))
            body = int(model.body_parentid[body])
        self._hinges = np.array([j for j in joints if int(model.jnt_type[j]) == _HINGE], dtype=int)
        self._hinge_dofs = np.array([int(model.jnt_dofadr[j]) for j in self._hinges], dtype=int)
        self._slide_dofs = np.array([int(model.jnt_dofadr[j]) for j in joints if int(model.jnt_type[j]) == _SLIDE], dtype=int)
        self.hinge_mask = np.zeros(model.nv, dtype=np.bool_)  # the chain's dofs, for the compiled bounds
        self.slide_mask = np.zeros(model.nv, dtype=np.bool_)
        self.hinge_mask[self._hinge_dofs] = True
        self.slide_mask[self._slide_dofs] = True
        self.affine = self._hinges.size == 0
        self.reach_bound = self._global_reach(model) if self._slide_dofs.size == 0 else None
        self._jacp = np.zeros((3, model.nv))
        self._jacp_dot = np.zeros((3, model.nv))
        self._y = np.zeros(self.dim)
        self._fixed_jacobian: tuple[mujoco.MjModel, NDArray[np.float64]] | None = None  # (model, J) when affine

    def position(self, model: mujoco.MjModel, data: mujoco.MjData) -> NDArray[np.float64]:
        self._y[:] = self._position(data)[self._rows]
        return self._y

    def position_jacobian(self, model: mujoco.MjModel, data: mujoco.MjData) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        self._jacobian(model, data, self._jacp)
        self._y[:] = self._position(data)[self._rows]
        return self._y, self._jacp[self._rows]

    def point_jacobian(self) -> NDArray[np.float64]:
        """The point's full translational Jacobian ``(3, nv)`` (every world axis, kept or not) at the configuration of
        the last :meth:`position_jacobian` call (a buffer of this object)."""
        return self._jacp

    def evaluate(
        self, model: mujoco.MjModel, data: mujoco.MjData
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        position = self._position(data)
        rows = self._rows
        if self.affine:  # slides only: the axes never turn, so J is the same (to the bit) at every configuration, Jdot = 0
            fixed = self._fixed_jacobian
            if fixed is None or fixed[0] is not model:
                self._jacobian(model, data, self._jacp)
                self._fixed_jacobian = fixed = (model, self._jacp[rows].copy())
            self._y[:] = position[rows]
            return self._y, fixed[1], self._jacp_dot[rows]
        self._jacobian(model, data, self._jacp)
        mujoco.mj_jacDot(model, data, self._jacp_dot, None, position, self._body_id)
        self._y[:] = position[rows]
        return self._y, self._jacp[rows], self._jacp_dot[rows]

    def _global_reach(self, model: mujoco.MjModel) -> float:
        """A bound on :meth:`reach` at every configuration, for a chain of hinges only [m].

        Each hinge's anchor is fixed in its parent's frame, so the distance from one hinge's
        anchor to the next one's, and from the last hinge's anchor to the point, is the same at
        every configuration; the distance from the point to any hinge axis is at most the sum of
        these segments from that hinge on (triangle inequality).
        """
        if self._hinges.size == 0:
            return 0.0
        data = mujoco.MjData(model)
        mujoco.mj_kinematics(model, data)
        anchors = data.xanchor[self._hinges][::-1]  # root to point
        points = np.vstack([anchors, self._position(data)[None, :]])
        segments = np.linalg.norm(np.diff(points, axis=0), axis=1)
        return float(segments.sum())

    def reach(self, data: mujoco.MjData) -> float:
        """``R``: the largest distance from the point to a hinge axis of its chain [m] (0 without hinges)."""
        if self._hinges.size == 0:
            return 0.0
        rel = self._position(data)[None, :] - data.xanchor[self._hinges]
        axis = data.xaxis[self._hinges]
        perp = rel - (rel * axis).sum(axis=1)[:, None] * axis
        return float(np.sqrt((perp * perp).sum(axis=1)).max())

    def kinematic_bounds(
        self, model: mujoco.MjModel, data: mujoco.MjData, delta: NDArray[np.float64], *, over_step: bool = True
    ) -> tuple[float, float, float]:
        if self.affine:
            self._jacobian(model, data, self._jacp)
            return affine_bound(np.ascontiguousarray(self._jacp[self._rows]), delta), 0.0, 0.0
        d1, d2, d3 = chain_bounds(self.reach(data), self.hinge_mask, self.slide_mask, delta, over_step)
        return float(d1), float(d2), float(d3)
