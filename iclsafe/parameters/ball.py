"""Euclidean ball ``||theta - center|| <= radius``."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._jit import jit
from ..exceptions import ConfigurationError
from .parameter_set import ParameterSet

KIND = 1
"""The code of a ball in the compiled kernels (its parameter rows: ``center``, ``[radius]``)."""


@jit
def ball_support(center, radius, phi):  # type: ignore[no-untyped-def]
    """``sigma(phi_i) = phi_i^T c + r ||phi_i||`` per row of ``phi`` ``(d, p)`` (``radius = [r]``)."""
    d, p = phi.shape
    out = np.zeros(d)
    for i in range(d):
        norm = 0.0
        for j in range(p):
            out[i] += phi[i, j] * center[j]
            norm += phi[i, j] * phi[i, j]
        out[i] += radius[0] * math.sqrt(norm)
    return out


@jit
def ball_project(center, radius, theta):  # type: ignore[no-untyped-def]
    """The member nearest ``theta``: ``theta`` itself inside, else its radial projection onto the sphere."""
    out = theta.copy()
    dist = 0.0
    for j in range(theta.size):
        dist += (theta[j] - center[j]) ** 2
    dist = math.sqrt(dist)
    if dist <= radius[0]:
        return out
    for j in range(theta.size):
        out[j] = center[j] + (theta[j] - center[j]) * (radius[0] / dist)
    return out


class Ball(ParameterSet):
    r"""The ball :math:`\Theta = \{\theta : \|\theta - c\| \le r\}`.

    Support function: :math:`\sigma(\phi) = \phi^T c + r\|\phi\|`. With
    ``center = 0`` and ``radius = theta_bar`` this is exactly the robust term
    :math:`\|\nabla B^T Y\|\bar\theta` of the paper's eq. 13.

    Args:
        radius: ``r > 0``.
        center: Shape ``(p,)``; the origin when omitted (then ``dim`` is required).
        dim: Number of parameters when ``center`` is omitted.
    """

    def __init__(self, radius: float, center: ArrayLike | None = None, dim: int | None = None) -> None:
        if center is None:
            if dim is None or int(dim) < 1:
                raise ConfigurationError(f"Ball needs a center or a positive dim, got center=None dim={dim}")
            c = np.zeros(int(dim))
        else:
            c = np.atleast_1d(np.asarray(center, dtype=float))
            if c.ndim != 1 or (dim is not None and c.size != dim):
                raise ConfigurationError(f"Ball center must be a vector of length {dim}, got shape {c.shape}")
        r = float(radius)
        if not (np.isfinite(r) and r > 0):
            raise ConfigurationError(f"Ball radius must be positive and finite, got {radius!r}")
        self._center = c
        self.radius = r
        self._radius = np.array([r])

    kind = KIND

    @property
    def kernel_params(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(center, [radius])``: the ball as the compiled kernels take it."""
        return self._center, self._radius

    @property
    def dim(self) -> int:
        return int(self._center.size)

    @property
    def norm_bound(self) -> float:
        return float(np.linalg.norm(self._center) + self.radius)

    @property
    def diameter(self) -> float:
        return 2.0 * self.radius

    @property
    def center(self) -> NDArray[np.float64]:
        return self._center.copy()

    def bounding_box(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self._center - self.radius, self._center + self.radius

    def farthest_distance(self, theta: NDArray[np.float64]) -> float:
        """``||theta - center|| + radius`` (the member opposite ``theta`` through the centre)."""
        return float(np.linalg.norm(np.asarray(theta, dtype=float) - self._center) + self.radius)

    def project(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        return ball_project(self._center, self._radius, np.ascontiguousarray(theta, dtype=float))

    def support(self, phi: NDArray[np.float64]) -> NDArray[np.float64]:
        rows = np.ascontiguousarray(np.atleast_2d(phi), dtype=float)
        out = ball_support(self._center, self._radius, rows)
        return out if np.ndim(phi) > 1 else out[0]

    def contains(self, theta: ArrayLike, tol: float = 1e-12) -> bool:
        t = np.asarray(theta, dtype=float)
        return bool(t.shape == self._center.shape and np.linalg.norm(t - self._center) <= self.radius + tol)

    def describe(self) -> str:
        return f"Ball(center={self._center.tolist()}, radius={self.radius})"

    def __repr__(self) -> str:
        return self.describe()
