"""The paper's parabolic barrier ``y1^2 / c - y2 - c <= 0`` (eq. 26, third row)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ConfigurationError
from .barrier import Barrier, clip_to_box


class Parabola(Barrier):
    r"""Region above an upward parabola: :math:`h(y) = y_1^2/c - y_2 - c`.

    Safe where :math:`y_2 \ge y_1^2/c - c`; vertex at ``(0, -c)``. With the two
    half-planes ``y1 + y2 - c <= 0`` and ``-y1 + y2 - c <= 0`` it gives the safe set of
    the paper's Section VI (corners at ``(+-c, 0)``, apex ``(0, c)``).

    Args:
        c: Shape constant ``c > 0`` [units of ``y``].
        name: Label.
    """

    def __init__(self, c: float, name: str = "parabola") -> None:
        if not (np.isfinite(c) and c > 0):
            raise ConfigurationError(f"Parabola constant c must be positive and finite, got {c!r}")
        self.c = float(c)
        self.name = name
        self.dim = 2
        self._hess = np.array([[2.0 / self.c, 0.0], [0.0, 0.0]])

    def value(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        y = np.asarray(y)
        return y[..., 0] ** 2 / self.c - y[..., 1] - self.c

    def gradient(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.array([2.0 * y[0] / self.c, -1.0])

    def hessian(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        return self._hess.copy()

    def evaluate(self, y: NDArray[np.float64]) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
        y0 = float(y[0])
        return y0 * y0 / self.c - float(y[1]) - self.c, np.array([2.0 * y0 / self.c, -1.0]), self._hess

    def evaluate_into(self, y: NDArray[np.float64], gradient: NDArray[np.float64], hessian: NDArray[np.float64]) -> float:
        y0, c = float(y[0]), self.c
        gradient[0] = 2.0 * y0 / c
        gradient[1] = -1.0
        hessian[0, 0] = 2.0 / c
        hessian[0, 1] = hessian[1, 0] = hessian[1, 1] = 0.0
        return y0 * y0 / c - float(y[1]) - c

    def derivative_bounds(self, y: NDArray[np.float64], radius: float) -> tuple[float, float, float]:
        """``||grad|| = sqrt(1 + (2 y1 / c)^2)`` at most at ``|y1| + radius``; constant Hessian ``diag(2/c, 0)``; no third derivative."""
        reach = abs(float(y[0])) + radius
        return math.sqrt(1.0 + (2.0 * reach / self.c) ** 2), 2.0 / self.c, 0.0

    def boundary(self, lower: NDArray[np.float64], upper: NDArray[np.float64], n: int = 400) -> list[NDArray[np.float64]]:
        y1 = np.linspace(lower[0], upper[0], n)
        pts = np.column_stack([y1, y1**2 / self.c - self.c])
        return clip_to_box(pts, np.asarray(lower), np.asarray(upper))
