"""Axis-aligned box ``lo <= theta <= hi``."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._jit import inline_jit, jit
from ..exceptions import ConfigurationError
from .parameter_set import ParameterSet

KIND = 0
"""The code of a box in the compiled kernels (its parameter rows: ``lower``, ``upper``)."""


@inline_jit
def box_support(lower, upper, phi):  # type: ignore[no-untyped-def]
    """``sigma(phi_i) = sum_j (phi_ij m_j + |phi_ij| r_j)`` per row of ``phi`` ``(d, p)``, centre ``m``, half-widths ``r``."""
    d, p = phi.shape
    out = np.zeros(d)
    for i in range(d):
        for j in range(p):
            mid = 0.5 * (lower[j] + upper[j])
            half = 0.5 * (upper[j] - lower[j])
            out[i] += phi[i, j] * mid + abs(phi[i, j]) * half
    return out


@jit
def box_project(lower, upper, theta):  # type: ignore[no-untyped-def]
    """The member nearest ``theta``: ``theta`` clipped to ``[lower, upper]``."""
    out = theta.copy()
    for j in range(theta.size):
        out[j] = min(max(theta[j], lower[j]), upper[j])
    return out


class Box(ParameterSet):
    r"""The box :math:`\Theta = \{\theta : lo \le \theta \le hi\}`.

    Support function: :math:`\sigma(\phi) = \sum_j \max(\phi_j lo_j, \phi_j hi_j)
    = \phi^T m + |\phi|^T r` with centre ``m`` and half-widths ``r``. This is the
    default for MuJoCo models: the mass scale enters the rows with a sign that the
    box keeps (a ball around the origin would admit negative masses and make the
    robust rows infeasible).

    Args:
        lower: Lower bounds, shape ``(p,)``.
        upper: Upper bounds, shape ``(p,)``, each ``>= lower``.
    """

    def __init__(self, lower: ArrayLike, upper: ArrayLike) -> None:
        lo = np.atleast_1d(np.asarray(lower, dtype=float))
        hi = np.atleast_1d(np.asarray(upper, dtype=float))
        if lo.ndim != 1 or lo.shape != hi.shape:
            raise ConfigurationError(
                f"Box bounds must be two vectors of equal length, got shapes {lo.shape} and {hi.shape}"
            )
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ConfigurationError(f"Box bounds must be finite, got lower={lo.tolist()} upper={hi.tolist()}")
        bad = np.flatnonzero(hi < lo)
        if bad.size:
            j = int(bad[0])
            raise ConfigurationError(
                f"Box bound {j}: upper={hi[j]} is below lower={lo[j]}; need lower <= upper"
            )
        self.lower = lo
        self.upper = hi
        self._mid = 0.5 * (lo + hi)

    kind = KIND

    @property
    def kernel_params(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(lower, upper)``: the box as the compiled kernels take it."""
        return self.lower, self.upper

    @property
    def dim(self) -> int:
        return int(self.lower.size)

    @property
    def norm_bound(self) -> float:
        return float(np.linalg.norm(np.maximum(np.abs(self.lower), np.abs(self.upper))))

    @property
    def diameter(self) -> float:
        return float(np.linalg.norm(self.upper - self.lower))

    @property
    def center(self) -> NDArray[np.float64]:
        return self._mid.copy()

    def bounding_box(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self.lower.copy(), self.upper.copy()

    def farthest_distance(self, theta: NDArray[np.float64]) -> float:
        """The distance to the farthest vertex: ``|| max(|theta - lower|, |upper - theta|) ||`` entry by entry."""
        theta = np.asarray(theta, dtype=float)
        return float(np.linalg.norm(np.maximum(np.abs(theta - self.lower), np.abs(self.upper - theta))))

    def project(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        return box_project(self.lower, self.upper, np.ascontiguousarray(theta, dtype=float))

    def support(self, phi: NDArray[np.float64]) -> NDArray[np.float64]:
        rows = np.ascontiguousarray(np.atleast_2d(phi), dtype=float)
        out = box_support(self.lower, self.upper, rows)
        return out if np.ndim(phi) > 1 else out[0]

    def contains(self, theta: ArrayLike, tol: float = 1e-12) -> bool:
        t = np.asarray(theta, dtype=float)
        return bool(t.shape == self.lower.shape and np.all(t >= self.lower - tol) and np.all(t <= self.upper + tol))

    def describe(self) -> str:
        return f"Box(lower={self.lower.tolist()}, upper={self.upper.tolist()})"

    def __repr__(self) -> str:
        return self.describe()
