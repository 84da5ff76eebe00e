"""Keep-out disk (ball) barrier ``radius - ||y - center|| <= 0``."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._jit import jit
from ..exceptions import ConfigurationError
from .surface import Circle, Surface
from .barrier import CompiledBarrier, clip_to_box

KIND = 2
"""The keep-out disk's code in the row kernels' dispatch."""


@jit
def _distance(params, y, k):  # type: ignore[no-untyped-def]
    """``||y - y_c||`` with ``params = [y_c, r]``."""
    dist = 0.0
    for a in range(k):
        dist += (y[a] - params[a]) ** 2
    return math.sqrt(dist)


@jit
def disk_value(params, y, k):  # type: ignore[no-untyped-def]
    """``r - ||y - y_c||``."""
    return params[k] - _distance(params, y, k)


@jit
def disk_gradient(params, y, k, g):  # type: ignore[no-untyped-def]
    """``-u`` into ``g``, ``u = (y - y_c) / ||y - y_c||`` (at the centre, deep in the unsafe set, ``u = e_1``)."""
    dist = _distance(params, y, k)
    for a in range(k):
        g[a] = 0.0
    if dist <= 1e-12 * params[k]:
        g[0] = -1.0
        return
    for a in range(k):
        g[a] = -(y[a] - params[a]) / dist


@jit
def disk_hessian(params, y, k, H):  # type: ignore[no-untyped-def]
    """``(u u^T - I) / ||y - y_c||`` into ``H`` (at the centre: ``u = e_1`` over ``1e-12 r``)."""
    dist = _distance(params, y, k)
    u = np.zeros(k)
    if dist <= 1e-12 * params[k]:
        dist = 1e-12 * params[k]
        u[0] = 1.0
    else:
        for a in range(k):
            u[a] = (y[a] - params[a]) / dist
    for a in range(k):
        for b in range(k):
            H[a, b] = (u[a] * u[b] - (1.0 if a == b else 0.0)) / dist


@jit
def disk_bounds(params, y, k, radius):  # type: ignore[no-untyped-def]
    r"""With ``r = ||y' - y_c|| >= ||y - y_c|| - radius =: r_min``: unit gradient,
    :math:`\|\nabla^2 h\| = 1/r` and :math:`|\nabla^3 h[e,e,e]| = 3 |e^Tu| (1 - (e^Tu)^2)/r^2 \le 3/r^2`;
    ``inf`` if the ball reaches the centre."""
    r_min = _distance(params, y, k) - radius
    if r_min <= 0.0:
        return 1.0, np.inf, np.inf
    return 1.0, 1.0 / r_min, 3.0 / (r_min * r_min)


class KeepOutDisk(CompiledBarrier):
    r"""Outside of a disk (ball in ``k`` dimensions): :math:`h(y) = r - \|y - y_c\|`.

    ``h`` is the signed distance to the circle, positive inside (unsafe). With
    :math:`u = (y - y_c)/\|y - y_c\|`: gradient :math:`-u`, Hessian
    :math:`-(I - u u^T)/\|y - y_c\|` (smooth everywhere except the centre, which lies
    deep in the unsafe region). Unions of keep-out disks make the safe set non-convex.

    Args:
        center: Centre ``y_c``, shape ``(k,)``.
        radius: ``r > 0`` [units of ``y``].
        name: Label.
    """

    def __init__(self, center: ArrayLike, radius: float, name: str = "keep_out") -> None:
        c = np.atleast_1d(np.asarray(center, dtype=float))
        if c.ndim != 1 or not np.all(np.isfinite(c)):
            raise ConfigurationError(f"KeepOutDisk center must be a finite vector, got {center!r}")
        if not (np.isfinite(radius) and radius > 0):
            raise ConfigurationError(f"KeepOutDisk radius must be positive and finite, got {radius!r}")
        self.center = c
        self.radius = float(radius)
        self.name = name
        self.dim = int(c.size)
        self.params = np.append(c, self.radius)

    def surfaces(self, lower: NDArray[np.float64], upper: NDArray[np.float64]) -> list[Surface]:
        """The planar disk's circle."""
        return [Circle(self.center.copy(), self.radius)] if self.dim == 2 else []

    kind = KIND
    value_kernel = staticmethod(disk_value)
    gradient_kernel = staticmethod(disk_gradient)
    hessian_kernel = staticmethod(disk_hessian)
    bounds_kernel = staticmethod(disk_bounds)

    def boundary(self, lower: NDArray[np.float64], upper: NDArray[np.float64], n: int = 400) -> list[NDArray[np.float64]]:
        if self.dim != 2:
            return []
        a = np.linspace(0.0, 2.0 * np.pi, n)
        pts = self.center + self.radius * np.column_stack([np.cos(a), np.sin(a)])
        return clip_to_box(pts, np.asarray(lower), np.asarray(upper))
