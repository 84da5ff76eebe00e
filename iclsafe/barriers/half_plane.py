"""Half-plane (half-space) barrier ``n^T y - offset <= 0``."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ConfigurationError
from .surface import Segment, Surface
from .barrier import Barrier, clip_to_box


class HalfPlane(Barrier):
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
        self._zero_hessian = np.zeros((self.dim, self.dim))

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

    def value(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.asarray(y) @ self.normal - self.offset

    def gradient(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.normal.copy()

    def hessian(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        return self._zero_hessian.copy()

    def evaluate(self, y: NDArray[np.float64]) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
        return float(y @ self.normal) - self.offset, self.normal, self._zero_hessian

    def evaluate_into(self, y: NDArray[np.float64], gradient: NDArray[np.float64], hessian: NDArray[np.float64]) -> float:
        gradient[:] = self.normal
        hessian[:] = 0.0
        return float(y @ self.normal) - self.offset

    def derivative_bounds(self, y: NDArray[np.float64], radius: float) -> tuple[float, float, float]:
        """``(||n||, 0, 0)``: constant gradient, no curvature."""
        return float(np.linalg.norm(self.normal)), 0.0, 0.0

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
