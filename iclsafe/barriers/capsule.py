"""Keep-out capsule barrier ``radius - dist(y, [a, b]) <= 0``: the points farther than ``radius`` from a segment."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._jit import jit
from ..exceptions import ConfigurationError
from .barrier import CompiledBarrier, clip_to_box

KIND = 3
"""The keep-out capsule's code in the row kernels' dispatch."""


@jit
def _along(params, y, k):  # type: ignore[no-untyped-def]
    """``((y - a)^T (b - a), ||b - a||^2)`` with ``params = [a, b, r]``."""
    length2 = 0.0
    along = 0.0
    for i in range(k):
        w = params[k + i] - params[i]
        length2 += w * w
        along += (y[i] - params[i]) * w
    return along, length2


@jit
def _offset(params, y, k, out):  # type: ignore[no-untyped-def]
    """``y - p(y)`` into ``out`` (``p`` the closest point of the segment); returns ``(s, L, ||y - p||)``: the position
    ``s`` of ``y`` along the axis from ``a`` (unclamped, in units of ``y``) and the segment's length ``L``."""
    along, length2 = _along(params, y, k)
    t = min(max(along / length2, 0.0), 1.0) if length2 > 0.0 else 0.0
    dist2 = 0.0
    for i in range(k):
        out[i] = y[i] - (params[i] + t * (params[k + i] - params[i]))
        dist2 += out[i] * out[i]
    length = math.sqrt(length2)
    return (along / length if length > 0.0 else 0.0), length, math.sqrt(dist2)


@jit
def capsule_value(params, y, k):  # type: ignore[no-untyped-def]
    """``r - dist(y, [a, b])``."""
    return params[2 * k] - _offset(params, y, k, np.empty(k))[2]


@jit
def capsule_gradient(params, y, k, g):  # type: ignore[no-untyped-def]
    """``-u`` into ``g``, ``u = (y - p(y)) / ||y - p(y)||`` (on the segment, deep in the unsafe set: ``u = e_1``)."""
    dist = _offset(params, y, k, g)[2]
    if dist <= 1e-12 * params[2 * k]:
        for i in range(k):
            g[i] = 0.0
        g[0] = -1.0
        return
    for i in range(k):
        g[i] = -g[i] / dist


@jit
def capsule_hessian(params, y, k, H):  # type: ignore[no-untyped-def]
    """``-(I - u u^T - w w^T) / d`` beside the segment (``w`` its unit axis), ``-(I - u u^T) / d`` beyond an end
    (the sphere around it); one-sided on the planes through the ends, where the Hessian jumps."""
    u = np.zeros(k)
    along, length, dist = _offset(params, y, k, u)
    if dist <= 1e-12 * params[2 * k]:
        dist = 1e-12 * params[2 * k]
        for i in range(k):
            u[i] = 0.0
        u[0] = 1.0
    else:
        for i in range(k):
            u[i] /= dist
    beside = length > 0.0 and 0.0 < along < length
    for i in range(k):
        for j in range(k):
            axial = (params[k + i] - params[i]) * (params[k + j] - params[j]) / (length * length) if beside else 0.0
            H[i, j] = (u[i] * u[j] + axial - (1.0 if i == j else 0.0)) / dist


@jit
def capsule_bounds(params, y, k, radius):  # type: ignore[no-untyped-def]
    r"""Over the ball of ``radius`` around ``y``, with ``d_min = dist(y) - radius``: unit gradient; the gradient of
    the distance to a convex set is ``1/d_min``-Lipschitz where the distance is at least ``d_min`` (its Hessian,
    where it exists, has eigenvalues in ``[0, 1/d]``); the third derivative is that of a cylinder or a sphere,
    ``<= 3/d_min^2``, unless the ball reaches a plane through an end, where the Hessian jumps (``inf``).
    ``inf`` bounds where the ball reaches the segment."""
    along, length, dist = _offset(params, y, k, np.empty(k))
    d_min = dist - radius
    if d_min <= 0.0:
        return 1.0, np.inf, np.inf
    if abs(along) <= radius or abs(along - length) <= radius:
        return 1.0, 1.0 / d_min, np.inf
    return 1.0, 1.0 / d_min, 3.0 / (d_min * d_min)


class KeepOutCapsule(CompiledBarrier):
    r"""Outside of a capsule: :math:`h(y) = r - \operatorname{dist}(y, [a, b])`, the points of ``R^k`` farther than
    ``r`` from the segment from ``a`` to ``b`` (a link, a pillar, a cable; in the plane a stadium).

    ``h`` is the signed distance to the capsule's surface, positive inside (unsafe). With ``p(y)`` the closest point
    of the segment and :math:`u = (y - p)/\|y - p\|`: gradient :math:`-u`; Hessian :math:`-(I - u u^T - w w^T)/d`
    beside the segment (``w`` its unit axis) and :math:`-(I - u u^T)/d` beyond its ends. ``h`` has a Lipschitz
    gradient (``1/d``), not a continuous Hessian: it jumps on the two planes through the ends. The discrete-step rows
    need only the gradient and its Lipschitz bound (:meth:`derivative_bounds`), so they stay exact for known
    parameters and sound for unknown ones; ``a = b`` is a ball (:class:`KeepOutDisk`).

    Args:
        start: ``a``, shape ``(k,)``.
        end: ``b``, shape ``(k,)``.
        radius: ``r > 0`` [units of ``y``].
        name: Label.
    """

    def __init__(self, start: ArrayLike, end: ArrayLike, radius: float, name: str = "keep_out_capsule") -> None:
        a = np.atleast_1d(np.asarray(start, dtype=float))
        b = np.atleast_1d(np.asarray(end, dtype=float))
        if a.ndim != 1 or a.shape != b.shape or not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            raise ConfigurationError(f"KeepOutCapsule start and end must be finite vectors of one length, got {start!r} and {end!r}")
        if not (np.isfinite(radius) and radius > 0):
            raise ConfigurationError(f"KeepOutCapsule radius must be positive and finite, got {radius!r}")
        self.start, self.end = a, b
        self.radius = float(radius)
        self.name = name
        self.dim = int(a.size)
        self.params = np.concatenate([a, b, [self.radius]])

    kind = KIND
    value_kernel = staticmethod(capsule_value)
    gradient_kernel = staticmethod(capsule_gradient)
    hessian_kernel = staticmethod(capsule_hessian)
    bounds_kernel = staticmethod(capsule_bounds)

    def boundary(self, lower: NDArray[np.float64], upper: NDArray[np.float64], n: int = 400) -> list[NDArray[np.float64]]:
        """The planar capsule's outline (a stadium): two sides and two half circles."""
        if self.dim != 2:
            return []
        axis = self.end - self.start
        heading = math.atan2(axis[1], axis[0]) if np.any(axis != 0.0) else 0.0
        half = np.linspace(-0.5 * np.pi, 0.5 * np.pi, max(n // 2, 2))
        around_end = self.end + self.radius * np.column_stack([np.cos(heading + half), np.sin(heading + half)])
        around_start = self.start + self.radius * np.column_stack([np.cos(heading + np.pi + half), np.sin(heading + np.pi + half)])
        outline = np.vstack([around_end, around_start, around_end[:1]])
        return clip_to_box(outline, np.asarray(lower), np.asarray(upper))
