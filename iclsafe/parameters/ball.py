"""Euclidean ball ``||theta - center|| <= radius``."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ConfigurationError
from .parameter_set import ParameterSet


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

    def project(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        t = np.asarray(theta, dtype=float)
        offset = t - self._center
        distance = float(np.linalg.norm(offset))
        return t.copy() if distance <= self.radius else self._center + offset * (self.radius / distance)

    def support(self, phi: NDArray[np.float64]) -> NDArray[np.float64]:
        return phi @ self._center + self.radius * np.linalg.norm(phi, axis=-1)

    def contains(self, theta: ArrayLike, tol: float = 1e-12) -> bool:
        t = np.asarray(theta, dtype=float)
        return bool(t.shape == self._center.shape and np.linalg.norm(t - self._center) <= self.radius + tol)

    def describe(self) -> str:
        return f"Ball(center={self._center.tolist()}, radius={self.radius})"

    def __repr__(self) -> str:
        return self.describe()
