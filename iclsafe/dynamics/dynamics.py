"""What the controller knows about a plant: the extension point for plant forms."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from ..barriers import BarrierSet
from ..rows import RowBuilder


class Dynamics(ABC):
    r"""A control-affine model that is linear in unknown parameters ``theta``.

    It is the controller's knowledge of the plant: the structure and every known
    quantity, never the true ``theta``. Per physics step the closed loop calls

    1. :meth:`update` with the measured state ``(q, v)`` at time ``t``;
    2. :meth:`inverse_dynamics` (nominal controller) and the rows of the
       :class:`~iclsafe.dynamics.RowBuilder` that :meth:`bind` returned (safety filter) at that state;
    3. :meth:`icl_increment` after the plant stepped, giving ``(Y_k, z_k)`` with
       ``z_k = Y_k theta`` exact to round-off for the way the plant is stepped.

    **The step's state snapshot.** :meth:`update` is the one place that reads the state into the
    model for the controller, the rows and the estimator: it fills the step's quantities once
    (for a MuJoCo model the mass matrix, the bias and passive forces: ``Mbar``, ``cbar``,
    ``f_known``), and the kinematics of each set of coordinates are evaluated at most once per
    update and shared by every reader (:meth:`EulerLagrangeDynamics.kinematics`). The stages read
    these public fields and never each other's state; the rows' look-ahead configurations use a
    scratch copy of the model's data of their own.

    Attributes:
        theta_names: Names of the parameters, length ``p``.
        n_inputs: ``m``.
        n_equations: Rows ``n`` of ``Y_k``.
        dt: Physics step [s].
        u_lower, u_upper: Actuator limits, shape ``(m,)`` (``+-inf`` when unlimited).
        input_names: Names of the inputs, length ``m``.
    """

    theta_names: tuple[str, ...]
    n_inputs: int
    n_equations: int
    dt: float
    u_lower: NDArray[np.float64]
    u_upper: NDArray[np.float64]
    input_names: tuple[str, ...]

    @property
    def n_theta(self) -> int:
        return len(self.theta_names)

    @abstractmethod
    def update(self, q: NDArray[np.float64], v: NDArray[np.float64], t: float) -> None:
        """Evaluate every state-dependent quantity at ``(q, v, t)``."""

    @abstractmethod
    def inverse_dynamics(self, command: NDArray[np.float64], theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """Input that produces the commanded derivative of the velocity-level state.

        ``command`` is ``qddot`` for an Euler-Lagrange model and ``xdot`` for the paper
        form; ``theta`` the parameters to use (the estimate, or the truth for a
        nominal that knows it). Returns shape ``(m,)``.
        """

    @abstractmethod
    def bind(self, barrier_sets: Sequence[BarrierSet], *, compiled: bool = True) -> RowBuilder:
        """Check the barrier sets against this model and return the builder of their rows (once, before a run).

        The builder's rows stack every barrier of every set, in order, at the last :meth:`update`.
        ``compiled=False`` asks for the plain NumPy path (the reference the kernels are tested against).
        """

    @abstractmethod
    def icl_increment(
        self, u: NDArray[np.float64], q_next: NDArray[np.float64], v_next: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(Y_k, z_k)`` of the step from the last :meth:`update` state under input ``u``."""

    @abstractmethod
    def configuration_names(self) -> tuple[str, ...]:
        """Names of the entries of ``q`` (for recordings)."""
