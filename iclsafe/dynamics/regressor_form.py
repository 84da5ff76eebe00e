r"""The paper's form, ``xdot = Y(x, t) theta + g(x) u`` (eq. 1), stepped by explicit Euler.

**ICL data.** With ``x_{k+1} = x_k + h (Y(x_k, t_k) theta + g(x_k) u_k)`` the increment
``z_k = x_{k+1} - x_k - h g(x_k) u_k`` equals ``Y_k theta`` with ``Y_k = h Y(x_k, t_k)``
exactly (to round-off): the windowed sums are the Riemann sums of eq. 5 and 6 taken the way
the plant is stepped.

**Barrier rows** (relative degree 1, eq. 12 and 16 made sound for the Euler step):
:class:`~iclsafe.dynamics.regressor_rows.RegressorRowBuilder`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..barriers import BarrierSet
from ..exceptions import ConfigurationError
from ._dynamics_kernels import regressor_increment, regressor_inverse
from .compiled_regressor import registered
from .dynamics import Dynamics
from .regressor_rows import RegressorRowBuilder
from ..rows import RowBuilder

Regressor = Callable[[NDArray[np.float64], float], NDArray[np.float64]]
InputMatrix = Callable[[NDArray[np.float64]], NDArray[np.float64]]


@dataclass(frozen=True)
class RegressorModel:
    """The known structure of ``xdot = Y(x, t) theta + g(x) u``.

    Attributes:
        regressor: ``Y(x, t)``, returns shape ``(n, p)``.
        input_matrix: ``g(x)``, returns shape ``(n, m)``; or the matrix itself when ``g``
            is constant (then its pseudo-inverse is computed once).
        n_states, n_inputs, n_theta: ``n``, ``m``, ``p``.
        theta_names: Names of the parameters (default ``theta_1..theta_p``).
        state_names: Names of the states (default ``x_1..x_n``).
        compiled: A compiled form of ``regressor`` (:mod:`iclsafe.dynamics.compiled_regressor`: an instance of a
            ``NamedTuple`` class with a registered kernel), or ``None``. With one, and a constant ``g``, a run's
            steps can be compiled chunks; ``regressor`` should then call the same kernel (same numbers).
    """

    regressor: Regressor
    input_matrix: InputMatrix | NDArray[np.float64]
    n_states: int
    n_inputs: int
    n_theta: int
    theta_names: tuple[str, ...] = ()
    state_names: tuple[str, ...] = ()
    compiled: Any = None

    def __post_init__(self) -> None:
        if not self.theta_names:
            object.__setattr__(self, "theta_names", tuple(f"theta_{j + 1}" for j in range(self.n_theta)))
        if not self.state_names:
            object.__setattr__(self, "state_names", tuple(f"x_{j + 1}" for j in range(self.n_states)))
        if len(self.theta_names) != self.n_theta or len(self.state_names) != self.n_states:
            raise ConfigurationError("theta_names / state_names do not match n_theta / n_states")
        if not callable(self.input_matrix):
            g = np.asarray(self.input_matrix, dtype=float)
            if g.shape != (self.n_states, self.n_inputs):
                raise ConfigurationError(f"input matrix has shape {g.shape}, expected ({self.n_states}, {self.n_inputs})")
            object.__setattr__(self, "input_matrix", g)
        if self.compiled is not None and not registered(self.compiled):
            raise ConfigurationError(
                f"compiled={self.compiled!r}: no compiled regressor is registered for {type(self.compiled).__qualname__} "
                "(iclsafe.dynamics.compiled_regressor.register_regressor)"
            )

    @property
    def constant_input(self) -> bool:
        """``g`` does not depend on the state."""
        return not callable(self.input_matrix)

    def evaluate(self, x: NDArray[np.float64], t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(Y(x, t), g(x))``, checked for shape."""
        Y = np.asarray(self.regressor(x, t), dtype=float)
        g = self.input_matrix if not callable(self.input_matrix) else np.asarray(self.input_matrix(x), dtype=float)
        if Y.shape != (self.n_states, self.n_theta) or g.shape != (self.n_states, self.n_inputs):
            raise ConfigurationError(
                f"Y(x, t) has shape {Y.shape} and g(x) {g.shape}; expected ({self.n_states}, {self.n_theta}) "
                f"and ({self.n_states}, {self.n_inputs})"
            )
        return Y, g


class RegressorDynamics(Dynamics):
    """The controller's model of a paper-form plant: ``Y``, ``g`` known, ``theta`` not.

    Args:
        model: The known structure.
        dt: Physics step [s] (the plant's Euler step).
        u_lower, u_upper: Input limits, shape ``(m,)`` (default unlimited, as in the paper).
    """

    def __init__(
        self,
        model: RegressorModel,
        dt: float,
        u_lower: Sequence[float] | None = None,
        u_upper: Sequence[float] | None = None,
    ) -> None:
        if not (np.isfinite(dt) and dt > 0):
            raise ConfigurationError(f"dt must be positive and finite, got {dt!r}")
        self.structure = model
        self.dt = float(dt)
        self.theta_names = model.theta_names
        self.n_inputs = model.n_inputs
        self.n_equations = model.n_states
        self.input_names = tuple(f"u_{j + 1}" for j in range(model.n_inputs))
        self.u_lower = np.full(model.n_inputs, -np.inf) if u_lower is None else np.asarray(u_lower, dtype=float)
        self.u_upper = np.full(model.n_inputs, np.inf) if u_upper is None else np.asarray(u_upper, dtype=float)
        self._x = np.zeros(model.n_states)
        self._Y = np.zeros((model.n_states, model.n_theta))
        self._g = np.zeros((model.n_states, model.n_inputs))
        self._g_pinv: NDArray[np.float64] | None = (
            np.linalg.pinv(np.asarray(model.input_matrix, dtype=float)) if model.constant_input else None
        )
        self._Y_k = np.zeros((model.n_states, model.n_theta))  # the ICL data's regressor dt Y

    def update(self, q: NDArray[np.float64], v: NDArray[np.float64], t: float) -> None:
        """``x``, ``Y(x, t)`` and ``g(x)`` at the state ``q`` (``v`` is not read), into this object's own buffers
        (:attr:`state`, :attr:`regressor`, :attr:`input_matrix`: written in place, the rows' compiled step reads them)."""
        self._x[:] = np.asarray(q, dtype=float)
        Y, g = self.structure.evaluate(self._x, t)
        self._Y[:] = Y
        if not self.structure.constant_input:
            self._g_pinv = np.asarray(np.linalg.pinv(g), dtype=float)
        self._g[:] = g

    def configuration_names(self) -> tuple[str, ...]:
        return self.structure.state_names

    def inverse_dynamics(self, command: NDArray[np.float64], theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """``u = g^+ (xdot_cmd - Y theta)``."""
        assert self._g_pinv is not None  # set by __init__ (constant g) or update
        return regressor_inverse(self._g_pinv, self._Y, np.ascontiguousarray(theta, dtype=float), np.ascontiguousarray(command, dtype=float))

    def bind(self, barrier_sets: Sequence[BarrierSet], *, compiled: bool = True) -> RowBuilder:
        """Check the barrier sets against this model and return their row builder (once, before a run)."""
        return RegressorRowBuilder(self, barrier_sets, compiled=compiled)

    @property
    def state(self) -> NDArray[np.float64]:
        """``x_k`` of the last :meth:`update`, shape ``(n,)``."""
        return self._x

    @property
    def regressor(self) -> NDArray[np.float64]:
        """``Y(x_k, t_k)`` of the last :meth:`update`, shape ``(n, p)``."""
        return self._Y

    @property
    def input_matrix(self) -> NDArray[np.float64]:
        """``g(x_k)`` of the last :meth:`update`, shape ``(n, m)``."""
        return self._g

    def icl_increment(
        self, u: NDArray[np.float64], q_next: NDArray[np.float64], v_next: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(dt Y, x' - x - dt g u)`` (module docstring); the first is this object's buffer, refilled at the next call."""
        z = regressor_increment(self._x, np.ascontiguousarray(q_next, dtype=float), self._Y, self._g, np.ascontiguousarray(u, dtype=float),
                                self.dt, self._Y_k)
        return self._Y_k, z
