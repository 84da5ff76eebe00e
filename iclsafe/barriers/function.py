"""A barrier from user-supplied callables."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ConfigurationError
from .barrier import Barrier

ArrayFn = Callable[[NDArray[np.float64]], NDArray[np.float64]]
_FLOAT = np.dtype(np.float64)


class FunctionBarrier(Barrier):
    """Any smooth ``h(y)`` given as Python callables.

    Args:
        value: ``h``; called with shape ``(k,)`` (and, for drawing, ``(..., k)`` if it
            broadcasts).
        gradient: ``dh/dy``, returns shape ``(k,)``.
        dim: ``k``.
        hessian: ``d^2h/dy^2``, returns shape ``(k, k)``. When omitted it is taken by
            central differences of ``gradient`` with step ``fd_step`` (second-order
            accurate; supply it when you can).
        name: Label.
        fd_step: Finite-difference step [units of ``y``] for the Hessian.
        derivative_bounds: ``(y, radius) -> (G1, G2, G3)``, bounds on the norms of the
            gradient, Hessian and third derivative of ``h`` over the ball of ``radius``
            around ``y`` (see :meth:`Barrier.derivative_bounds`). Give it for a curved ``h``:
            the discrete-step rows are then certified. Without it they use an estimate
            and the barrier reports ``certified = False`` (listed in run summaries).
        linear: ``h`` is affine in ``y`` (no bounds needed; the rows are then exact).
    """

    def __init__(
        self,
        value: Callable[[NDArray[np.float64]], float | NDArray[np.float64]],
        gradient: ArrayFn,
        dim: int,
        hessian: ArrayFn | None = None,
        name: str = "function",
        fd_step: float = 1e-5,
        derivative_bounds: Callable[[NDArray[np.float64], float], tuple[float, float, float]] | None = None,
        linear: bool = False,
    ) -> None:
        if not callable(value) or not callable(gradient) or (hessian is not None and not callable(hessian)):
            raise ConfigurationError("FunctionBarrier value, gradient (and hessian, if given) must be callables")
        if int(dim) < 1:
            raise ConfigurationError(f"FunctionBarrier dim must be >= 1, got {dim!r}")
        if not (np.isfinite(fd_step) and fd_step > 0):
            raise ConfigurationError(f"FunctionBarrier fd_step must be positive, got {fd_step!r}")
        if derivative_bounds is not None and not callable(derivative_bounds):
            raise ConfigurationError("FunctionBarrier derivative_bounds must be a callable (y, radius) -> (G1, G2, G3)")
        self._bounds = derivative_bounds
        self.linear = bool(linear)
        self._gradient_norm: float | None = None  # (of a linear h, whose gradient is constant)
        self.certified = derivative_bounds is not None or self.linear
        self._value = value
        self._gradient = gradient
        self._hessian = hessian
        self.dim = int(dim)
        self.name = name
        self.fd_step = float(fd_step)

    def derivative_bounds(self, y: NDArray[np.float64], radius: float) -> tuple[float, float, float]:
        if self._bounds is None and self.linear:  # a constant gradient: exact (its norm, np.linalg.norm's sum, taken once)
            if self._gradient_norm is None:
                g = self.gradient(y)
                self._gradient_norm = math.sqrt(float(g.dot(g)))
            return self._gradient_norm, 0.0, 0.0
        if self._bounds is None:
            return super().derivative_bounds(y, radius)
        g1, g2, g3 = (float(b) for b in self._bounds(np.asarray(y, dtype=float), float(radius)))
        if not all(b >= 0 for b in (g1, g2, g3)):
            raise ConfigurationError(f"FunctionBarrier {self.name!r}: derivative_bounds returned {(g1, g2, g3)}; need three numbers >= 0")
        return g1, g2, g3

    def value(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        if type(y) is not np.ndarray or y.dtype is not _FLOAT:
            y = np.asarray(y, dtype=float)
        if y.ndim == 1:
            return np.asarray(self._value(y), dtype=float)
        flat = y.reshape(-1, self.dim)
        return np.array([float(self._value(p)) for p in flat]).reshape(y.shape[:-1])

    def gradient(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        if type(y) is not np.ndarray or y.dtype is not _FLOAT:
            y = np.asarray(y, dtype=float)
        g = self._gradient(y)
        if type(g) is not np.ndarray or g.dtype is not _FLOAT:
            g = np.asarray(g, dtype=float)
        if g.shape != (self.dim,):
            raise ConfigurationError(f"FunctionBarrier {self.name!r}: gradient returned shape {g.shape}, expected ({self.dim},)")
        return g

    def hessian(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        y = np.asarray(y, dtype=float)
        if self._hessian is not None:
            H = np.asarray(self._hessian(y), dtype=float)
            if H.shape != (self.dim, self.dim):
                raise ConfigurationError(
                    f"FunctionBarrier {self.name!r}: hessian returned shape {H.shape}, expected ({self.dim}, {self.dim})"
                )
            return H
        H = np.empty((self.dim, self.dim))
        for j in range(self.dim):
            e = np.zeros(self.dim)
            e[j] = self.fd_step
            H[:, j] = (self.gradient(y + e) - self.gradient(y - e)) / (2 * self.fd_step)
        return 0.5 * (H + H.T)
