"""A paper-form plant ``xdot = Y(x, t) theta + g(x) u`` stepped by explicit Euler."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..dynamics._dynamics_kernels import euler_step, squared_norm
from ..dynamics.regressor_form import RegressorModel
from ..exceptions import ConfigurationError, FaultError
from .plant import Plant


class EulerPlant(Plant):
    """``x_{k+1} = x_k + dt (Y(x_k, t_k) theta + g(x_k) u_k)``, the rule the ICL data assumes.

    (The paper simulated with ode45; stepping with the rule the data equation assumes
    keeps the ICL identity exact: see :mod:`iclsafe.dynamics.regressor_form`.)

    Args:
        model: Structure ``Y``, ``g``.
        theta: The true parameters, shape ``(p,)`` (hidden from the controller).
        dt: Step [s].
        u_lower, u_upper: Input limits (default unlimited).
    """

    def __init__(
        self,
        model: RegressorModel,
        theta: ArrayLike,
        dt: float,
        u_lower: ArrayLike | None = None,
        u_upper: ArrayLike | None = None,
    ) -> None:
        self.structure = model
        self._theta = np.asarray(theta, dtype=float)
        self._theta_initial = self._theta.copy()
        if self._theta.shape != (model.n_theta,):
            raise ConfigurationError(f"theta must have shape ({model.n_theta},), got {self._theta.shape}")
        if not (np.isfinite(dt) and dt > 0):
            raise ConfigurationError(f"dt must be positive and finite, got {dt!r}")
        self.dt = float(dt)
        self._lo = np.full(model.n_inputs, -np.inf) if u_lower is None else np.asarray(u_lower, dtype=float)
        self._hi = np.full(model.n_inputs, np.inf) if u_upper is None else np.asarray(u_upper, dtype=float)
        self._x = np.zeros(model.n_states)
        self._k = 0
        self._empty = np.zeros(0)

    @property
    def time(self) -> float:
        return self._k * self.dt

    def reset(self, q: NDArray[np.float64], v: NDArray[np.float64] | None = None) -> None:
        x = np.asarray(q, dtype=float)
        if x.shape != (self.structure.n_states,):
            raise ConfigurationError(f"initial state must have shape ({self.structure.n_states},), got {x.shape}")
        if not np.isfinite(x).all():
            raise ConfigurationError(f"initial state must be finite, got {x.tolist()}")
        self._x = x.copy()
        self._k = 0
        self._theta = self._theta_initial.copy()  # undo truth changes of an earlier run

    def state(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self._x.copy(), self._empty

    def step(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        applied = np.minimum(np.maximum(u, self._lo), self._hi)
        Y, g = self.structure.evaluate(self._x, self.time)
        x = euler_step(self._x, np.ascontiguousarray(Y), np.ascontiguousarray(g, dtype=float), self._theta, applied, self.dt)
        if not math.isfinite(squared_norm(x)):
            raise FaultError(
                f"non-finite state x={x.tolist()} after the step at t={self.time:.4f} s "
                f"(from x={self._x.tolist()} with u={np.asarray(u).tolist()})"
            )
        self._x = x
        self._k += 1
        return applied

    def true_theta(self) -> NDArray[np.float64]:
        return self._theta.copy()

    def set_true_parameter(self, index: int, value: float) -> None:
        """``theta[index] = value`` for the following steps."""
        self._theta = self._theta.copy()
        self._theta[int(index)] = float(value)
