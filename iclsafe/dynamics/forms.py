"""What the row builders read from a dynamics form: typing protocols.

A dynamics form builds its rows (``EulerLagrangeDynamics.row_builder`` makes an
:class:`~iclsafe.dynamics.euler_lagrange_rows.EulerLagrangeRowBuilder` of itself), so a rows module
must not import its form's module back, not even for its type hints: it names the form by the
attributes it reads, declared here. The forms satisfy these structurally (mypy checks it where a
form hands itself to its builder).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from ..barriers import Coordinates


class ChainForm(Protocol):
    """A MuJoCo chain in Euler-Lagrange form at its last update (``EulerLagrangeDynamics``, ``RigidBodyDynamics``):
    ``M(q, theta) vdot + ... = B u``, stepped by MuJoCo with the step ``dt`` [s]."""

    @property
    def model(self) -> mujoco.MjModel: ...
    @property
    def data(self) -> mujoco.MjData: ...
    @property
    def dt(self) -> float: ...
    @property
    def B(self) -> NDArray[np.float64]: ...  # (nv, nu): the actuation, generalized force per unit of input
    @property
    def fixed_inertia(self) -> NDArray[np.float64]: ...  # (nv, nv): armature and known implicit damping
    @property
    def implicit(self) -> float: ...  # 1.0 where the integrator makes the uncertain dampings implicit, else 0.0
    @property
    def configuration(self) -> NDArray[np.float64]: ...  # (nq,)
    @property
    def velocity(self) -> NDArray[np.float64]: ...  # (nv,)
    @property
    def uncertain_dofs(self) -> NDArray[np.int64]: ...  # (k,): the dof of each uncertain damping

    def kinematics(self, coordinates: "Coordinates") -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``(y, J, Jdot)`` of ``coordinates`` at the last update."""
        ...

    def effective_inertia(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """The inertia ``M_e(theta)`` one step of MuJoCo inverts, shape ``(nv, nv)``."""
        ...


class _StateSize(Protocol):
    @property
    def n_states(self) -> int: ...


class EulerLagrangeForm(ChainForm, Protocol):
    """A chain whose uncertain parameters are the mass scale and dampings (``EulerLagrangeDynamics``):
    ``M(q, theta) = s Mbar(q) + fixed inertia``, the bias ``s cbar(q, v)`` plus the known forces."""

    @property
    def Mbar(self) -> NDArray[np.float64]: ...  # (nv, nv): the mass matrix per unit of the mass scale
    @property
    def cbar(self) -> NDArray[np.float64]: ...  # (nv,): the bias per unit of the mass scale
    @property
    def f_known(self) -> NDArray[np.float64]: ...  # (nv,): the known generalized forces


class RegressorForm(Protocol):
    """The paper's form ``xdot = Y(x, t) theta + g(x) u`` at its last update, stepped by explicit Euler with ``dt`` [s]."""

    @property
    def dt(self) -> float: ...
    @property
    def structure(self) -> _StateSize: ...  # the known structure (its n_states)
    @property
    def state(self) -> NDArray[np.float64]: ...  # (n,)
    @property
    def regressor(self) -> NDArray[np.float64]: ...  # (n, p): Y(x, t)
    @property
    def input_matrix(self) -> NDArray[np.float64]: ...  # (n, m): g(x)


class PayloadBoxes(Protocol):
    """The consistent payloads of one body (``PayloadSet``): the mass range and centre-of-mass box [kg, m], and the box
    of the body's ten parameters over those payloads."""

    @property
    def mass(self) -> tuple[float, float]: ...
    @property
    def com_lower(self) -> tuple[float, float, float]: ...
    @property
    def com_upper(self) -> tuple[float, float, float]: ...

    def box(
        self, mass: tuple[float, float] | None = None, com: "tuple[ArrayLike, ArrayLike] | None" = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...


class RigidBodyForm(ChainForm, Protocol):
    """A chain whose declared bodies' ten inertial parameters are unknown (``RigidBodyDynamics``):
    ``M(q, theta) = M_0 + sum_j theta_j M_j``, the bias affine in ``theta`` too."""

    @property
    def M_f(self) -> NDArray[np.float64]: ...  # (nv, nv): the known inertia (every other body's, armature, known damping)
    @property
    def M_theta(self) -> NDArray[np.float64]: ...  # (p, nv, nv)
    @property
    def C_theta(self) -> NDArray[np.float64]: ...  # (nv, p)
    @property
    def f_0(self) -> NDArray[np.float64]: ...  # (nv,)
    @property
    def inertia_floor(self) -> NDArray[np.float64] | None: ...  # (p,): theta of the bodies without payload, or None
    @property
    def payload(self) -> PayloadBoxes | None: ...
