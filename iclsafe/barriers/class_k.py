r"""Extended class-K functions ``gamma`` for the barrier conditions.

The rows enforce :math:`\dot\psi \le -\gamma(\psi)` (relative degree 2) or
:math:`\dot B \le -\gamma(B)` (relative degree 1, eq. 12). An extended class-K ``gamma``
is zero at zero, strictly increasing, and so ``>= 0`` outside the set, which satisfies
condition (C1) (Remark 1).

The built-in functions are written once, as compiled functions beside their classes
(:func:`linear_gamma`, :func:`cubic_gamma`, and :func:`class_k_value` that dispatches on a
class's ``kind``); the classes' ``__call__`` and the row kernels both call them.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._jit import jit
from ..exceptions import ConfigurationError

LINEAR, CUBIC = 0, 1
"""The ``kind`` of :class:`Linear` and :class:`Cubic` (what the row kernels dispatch on)."""


@jit
def linear_gamma(gain, s):  # type: ignore[no-untyped-def]
    """``gain s`` (a float or an array)."""
    return gain * s


@jit
def cubic_gamma(gain, s):  # type: ignore[no-untyped-def]
    """``gain s^3`` (a float or an array)."""
    return gain * s * s * s


@jit
def class_k_value(kind, gain, s):  # type: ignore[no-untyped-def]
    """``gamma(s)`` of the built-in function of ``kind`` with ``gain``, for a float ``s``."""
    if kind == LINEAR:
        return linear_gamma(gain, s)
    return cubic_gamma(gain, s)


class ClassK(ABC):
    """An extended class-K function, applied element-wise."""

    @abstractmethod
    def __call__(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        """``gamma(s)`` element-wise."""


def _elementwise(gamma: Any, gain: float, s: Any) -> Any:
    """``gamma(gain, s)`` for a float, or element-wise for an array of any shape."""
    values = np.asarray(s, dtype=float)
    if values.ndim == 0:
        return gamma(gain, float(values))
    return gamma(gain, values)


def _positive_gain(gain: float, name: str) -> float:
    if not (isinstance(gain, (int, float)) and np.isfinite(gain) and gain > 0):
        raise ConfigurationError(f"{name} gain must be positive and finite, got {gain!r}")
    return float(gain)


class Linear(ClassK):
    """``gamma(s) = k s``."""

    kind = LINEAR

    def __init__(self, gain: float) -> None:
        self.gain = _positive_gain(gain, "Linear")

    def __call__(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        return _elementwise(linear_gamma, self.gain, s)

    def __repr__(self) -> str:
        return f"Linear({self.gain})"


class Cubic(ClassK):
    """``gamma(s) = k s^3``: the paper's choice (fast growth inside, slow near the boundary)."""

    kind = CUBIC

    def __init__(self, gain: float) -> None:
        self.gain = _positive_gain(gain, "Cubic")

    def __call__(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        return _elementwise(cubic_gamma, self.gain, s)

    def __repr__(self) -> str:
        return f"Cubic({self.gain})"
