"""The paper's parabolic barrier ``y1^2 / c - y2 - c <= 0`` (eq. 26, third row)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from .._jit import jit
from ..exceptions import ConfigurationError
from .barrier import CompiledBarrier, clip_to_box

KIND = 1
"""The parabola's code in the row kernels' dispatch."""


@jit
def parabola_value(params, y, k):  # type: ignore[no-untyped-def]
    """``y1^2 / c - y2 - c`` with ``params = [c, ...]``."""
    c = params[0]
    return y[0] * y[0] / c - y[1] - c


@jit
def parabola_gradient(params, y, k, g):  # type: ignore[no-untyped-def]
    """``(2 y1 / c, -1)`` into ``g``."""
    g[0] = 2.0 * y[0] / params[0]
    g[1] = -1.0


@jit
def parabola_hessian(params, y, k, H):  # type: ignore[no-untyped-def]
    """``diag(2 / c, 0)`` into ``H``."""
    H[0, 0] = 2.0 / params[0]
    H[0, 1] = 0.0
    H[1, 0] = 0.0
    H[1, 1] = 0.0


@jit
def parabola_bounds(params, y, k, radius):  # type: ignore[no-untyped-def]
    """``||grad|| = sqrt(1 + (2 y1 / c)^2)`` at most at ``|y1| + radius``; constant Hessian ``diag(2/c, 0)``; no third derivative."""
    c = params[0]
    reach = abs(y[0]) + radius
    return math.sqrt(1.0 + (2.0 * reach / c) ** 2), 2.0 / c, 0.0


class Parabola(CompiledBarrier):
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
        self.params = np.array([self.c, 0.0, 0.0])

    kind = KIND
    value_kernel = staticmethod(parabola_value)
    gradient_kernel = staticmethod(parabola_gradient)
    hessian_kernel = staticmethod(parabola_hessian)
    bounds_kernel = staticmethod(parabola_bounds)

    def boundary(self, lower: NDArray[np.float64], upper: NDArray[np.float64], n: int = 400) -> list[NDArray[np.float64]]:
        y1 = np.linspace(lower[0], upper[0], n)
        pts = np.column_stack([y1, y1**2 / self.c - self.c])
        return clip_to_box(pts, np.asarray(lower), np.asarray(upper))
