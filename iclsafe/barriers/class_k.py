r"""Extended class-K functions ``gamma`` for the barrier conditions.

The rows enforce :math:`\dot\psi \le -\gamma(\psi)` (relative degree 2) or
:math:`\dot B \le -\gamma(B)` (relative degree 1, eq. 12). An extended class-K ``gamma``
is zero at zero, strictly increasing, and so ``>= 0`` outside the set, which satisfies
condition (C1) (Remark 1).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ConfigurationError


class ClassK(ABC):
    """An extended class-K function, applied element-wise."""

    @abstractmethod
    def __call__(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        """``gamma(s)`` element-wise."""


def _positive_gain(gain: float, name: str) -> float:
    if not (isinstance(gain, (int, float)) and np.isfinite(gain) and gain > 0):
        raise ConfigurationError(f"{name} gain must be positive and finite, got {gain!r}")
    return float(gain)


class Linear(ClassK):
    """``gamma(s) = k s``."""

    def __init__(self, gain: float) -> None:
        self.gain = _positive_gain(gain, "Linear")

    def __call__(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.gain * s

    def __repr__(self) -> str:
        return f"Linear({self.gain})"


class Cubic(ClassK):
    """``gamma(s) = k s^3``: the paper's choice (fast growth inside, slow near the boundary)."""

    def __init__(self, gain: float) -> None:
        self.gain = _positive_gain(gain, "Cubic")

    def __call__(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        return self.gain * s * s * s

    def __repr__(self) -> str:
        return f"Cubic({self.gain})"
