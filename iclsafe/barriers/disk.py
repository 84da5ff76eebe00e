"""Keep-out disk (ball) barrier ``radius - ||y - center|| <= 0``."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ConfigurationError
from .surface import Circle, Surface
from .barrier import Barrier, clip_to_box


class KeepOutDisk(Barrier):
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
        self._eye = np.eye(self.dim)

    def surfaces(self, lower: NDArray[np.float64], upper: NDArray[np.float64]) -> list[Surface]:
        """The planar disk's circle."""
        return [Circle(self.center.copy(), self.radius)] if self.dim == 2 else []

    def value(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.radius - np.linalg.norm(np.asarray(y) - self.center, axis=-1)

    def _direction(self, y: NDArray[np.float64]) -> tuple[NDArray[np.float64], float]:
        d = np.asarray(y, dtype=float) - self.center
        r = float(np.sqrt(d @ d))
        if r <= 1e-12 * self.radius:  # the centre: any direction (it is deep in the unsafe set)
            return self._eye[0], 1e-12 * self.radius
        return d / r, r

    def gradient(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        return -self._direction(y)[0]

    def hessian(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        u, r = self._direction(y)
        return (np.outer(u, u) - self._eye) / r

    def evaluate(self, y: NDArray[np.float64]) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
        u, r = self._direction(y)
        return self.radius - float(np.linalg.norm(np.asarray(y) - self.center)), -u, (np.outer(u, u) - self._eye) / r

    def evaluate_into(self, y: NDArray[np.float64], gradient: NDArray[np.float64], hessian: NDArray[np.float64]) -> float:
        if self.dim != 2:
            return super().evaluate_into(y, gradient, hessian)
        dx, dy = float(y[0]) - float(self.center[0]), float(y[1]) - float(self.center[1])
        r = math.sqrt(dx * dx + dy * dy)
        if r <= 1e-12 * self.radius:  # the centre: any direction (it is deep in the unsafe set)
            dx, dy, r = self.radius * 1e-12, 0.0, self.radius * 1e-12
        ux, uy = dx / r, dy / r
        gradient[0], gradient[1] = -ux, -uy
        hessian[0, 0] = (ux * ux - 1.0) / r
        hessian[1, 1] = (uy * uy - 1.0) / r
        hessian[0, 1] = hessian[1, 0] = ux * uy / r
        return self.radius - math.sqrt((float(y[0]) - float(self.center[0])) ** 2 + (float(y[1]) - float(self.center[1])) ** 2)

    def derivative_bounds(self, y: NDArray[np.float64], radius: float) -> tuple[float, float, float]:
        r"""With ``r = ||y' - y_c|| >= ||y - y_c|| - radius =: r_min``: unit gradient,
        :math:`\|\nabla^2 h\| = 1/r` and :math:`|\nabla^3 h[e,e,e]| = 3 |e^Tu| (1 - (e^Tu)^2)/r^2 \le 3/r^2`;
        ``inf`` if the ball reaches the centre.
        """
        r_min = float(np.linalg.norm(np.asarray(y, dtype=float) - self.center)) - radius
        if r_min <= 0.0:
            return 1.0, math.inf, math.inf
        return 1.0, 1.0 / r_min, 3.0 / (r_min * r_min)

    def boundary(self, lower: NDArray[np.float64], upper: NDArray[np.float64], n: int = 400) -> list[NDArray[np.float64]]:
        if self.dim != 2:
            return []
        a = np.linspace(0.0, 2.0 * np.pi, n)
        pts = self.center + self.radius * np.column_stack([np.cos(a), np.sin(a)])
        return clip_to_box(pts, np.asarray(lower), np.asarray(upper))
