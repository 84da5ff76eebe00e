"""The simulated truth a controller acts on: the extension point for simulators."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray


class Plant(ABC):
    """A system with a true (hidden) parameter vector, stepped at a fixed rate.

    The closed loop only measures the state and applies inputs; the true parameters
    are exposed by :meth:`true_theta` for evaluation (summaries, the ``oracle`` mode,
    checking the certificate) and nothing in the controller reads them.

    Attributes:
        dt: Physics step [s].
    """

    dt: float

    @property
    @abstractmethod
    def time(self) -> float:
        """Simulation time [s]."""

    @abstractmethod
    def reset(self, q: NDArray[np.float64], v: NDArray[np.float64]) -> None:
        """Set the state and time 0.

        Raises:
            ConfigurationError: Wrong shape, or not finite.
        """

    @abstractmethod
    def state(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Measured ``(q, v)`` (copies). The paper form has ``v`` of length 0."""

    @abstractmethod
    def step(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        """Apply ``u`` for one step; return the input actually applied (after actuator limits).

        Raises:
            FaultError: ``u`` or the new state is not finite (the loop cannot go on from it).
        """

    @abstractmethod
    def true_theta(self) -> NDArray[np.float64]:
        """The true parameters (evaluation only)."""

    def set_true_parameter(self, index: int, value: float) -> None:
        """Change true parameter ``index`` to ``value`` between steps (a load picked up, a damping that changes).

        Plants that cannot do so raise :class:`~iclsafe.exceptions.ConfigurationError` (the default).
        """
        from ..exceptions import ConfigurationError

        raise ConfigurationError(f"{type(self).__name__} cannot change its true parameters during a run")

    def set_true_parameters(self, changes: Sequence[tuple[int, float]]) -> None:
        """Make several changes of :meth:`set_true_parameter` at once, as ``(index, value)`` pairs (a payload's mass and
        centre of mass move together; in between the parameters might not be physically consistent). The default
        makes them one by one."""
        for index, value in changes:
            self.set_true_parameter(index, value)
