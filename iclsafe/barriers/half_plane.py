"""Half-plane (half-space) barrier ``n^T y - offset <= 0``."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._jit import jit
from ..exceptions import ConfigurationError
from .surface import Segment, Surface
from .barrier import CompiledBarrier, clip_to_box

KIND = 0
"""The half-plane's code in the row kernels' dispatch."""


@jit
def half_plane_value(params, y, k):  # type: ignore[no-untyped-def]
    """``n^T y - b`` with ``params = [n, b]``."""
    value = -params[k]
    for a in range(k):
        value += params[a] * y[a]
    return value


@jit
def half_plane_gradient(params, y, k, g):  # type: ignore[no-untyped-def]
    """``n`` into ``g``."""
    for a in range(k):
        g[a] = params[a]


@jit
def half_plane_hessian(params, y, k, H):  # type: ignore[no-untyped-def]
    """Zero."""
    for a in range(k):
        for b in range(k):
            H[a, b] = 0.0


@jit
def half_plane_bounds(params, y, k, radius):  # type: ignore[no-untyped-def]
    """``(||n||, 0, 0)``: constant gradient, no curvature."""
    norm = 0.0
    for a in range(k):
        norm += params[a] * params[a]
    return math.sqrt(norm), 0.0, 0.0


class HalfPlane(CompiledBarrier):
    r"""Safe side of a hyperplane: :math:`h(y) = n^T y - b`, with ``n`` normalised.

    With a unit normal, ``h`` is the signed distance to the plane [units of ``y``];
    ``n`` points out of the safe set. Gradient ``n``, Hessian zero.

    Args:
        normal: Outward normal ``n``, shape ``(k,)``, non-zero.
        offset: ``b`` such that the plane is ``n^T y = b`` (with ``n`` as stored: after
            normalising when ``normalize``, i.e. the signed distance of the plane from
            the origin along ``n``).
        name: Label.
        normalize: Scale ``n`` to unit length (default). ``False`` keeps ``n`` as given,
            e.g. to reproduce the paper's ``B_1 = x_1 + x_2 - c`` value for value.
    """

    def __init__(self, normal: ArrayLike, offset: float, name: str = "half_plane", normalize: bool = True) -> None:
        n = np.atleast_1d(np.asarray(normal, dtype=float))
        norm = float(np.linalg.norm(n))
        if n.ndim != 1 or not np.isfinite(norm) or norm == 0.0:
            raise ConfigurationError(f"HalfPlane normal must be a non-zero finite vector, got {normal!r}")
        if not np.isfinite(offset):
            raise ConfigurationError(f"HalfPlane offset must be finite, got {offset!r}")
        self.normal = n / norm if normalize else n.copy()
        self.offset = float(offset)
        self.name = name
        self.dim = int(n.size)
        self.linear = True
        self.params = np.append(self.normal, self.offset)

    @classmethod
    def from_coefficients(
        cls, coefficients: ArrayLike, constant: float, name: str = "half_plane", normalize: bool = True
    ) -> "HalfPlane":
        """The half-plane ``a^T y + constant <= 0`` (e.g. eq. 26's ``x1 + x2 - c``).

        With ``normalize`` the values are rescaled by ``1/||a||`` (same zero set, same
        sign: a signed distance); without, ``h`` is ``a^T y + constant`` exactly.
        """
        a = np.asarray(coefficients, dtype=float)
        scale = float(np.linalg.norm(a)) if normalize else 1.0
        return cls(a, -float(constant) / scale, name=name, normalize=normalize)

    kind = KIND
    value_kernel = staticmethod(half_plane_value)
    gradient_kernel = staticmethod(half_plane_gradient)
    hessian_kernel = staticmethod(half_plane_hessian)
    bounds_kernel = staticmethod(half_plane_bounds)

    def surfaces(self, lower: NDArray[np.float64], upper: NDArray[np.float64]) -> list[Surface]:
        """The wall's pieces inside the box, as straight segments."""
        return [Segment(run[0], run[-1]) for run in self.boundary(lower, upper) if np.any(run[0] != run[-1])]

    def boundary(self, lower: NDArray[np.float64], upper: NDArray[np.float64], n: int = 400) -> list[NDArray[np.float64]]:
        if self.dim != 2:
            return []
        unit = self.normal / np.linalg.norm(self.normal)
        tangent = np.array([-unit[1], unit[0]])
        base = unit * self.offset / float(np.linalg.norm(self.normal))
        span = float(np.linalg.norm(np.asarray(upper) - np.asarray(lower))) + float(np.linalg.norm(base))
        s = np.linspace(-span, span, 4 * n)
        return clip_to_box(base + s[:, None] * tangent, np.asarray(lower), np.asarray(upper))
