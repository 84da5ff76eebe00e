"""The compact parameter set ``Theta`` of Assumption 1."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import ArrayLike, NDArray


class ParameterSet(ABC):
    r"""A compact set ``Theta`` known to contain the true parameters.

    It supplies the two numbers of Assumption 1 and the support function that the
    robust bound of eq. 13 generalises to:

    - :attr:`norm_bound` ``theta_bar``: :math:`\|\theta\| \le \bar\theta` for all
      :math:`\theta \in \Theta`;
    - :attr:`diameter`: :math:`\|\theta_1 - \theta_2\| \le` diameter for all members
      (the smallest valid ``vartheta_bar``);
    - :meth:`support`: :math:`\sigma_\Theta(\phi) = \max_{\theta\in\Theta}\phi^T\theta`,
      the tightest bound on the uncertain term of a constraint row.
    """

    @property
    @abstractmethod
    def dim(self) -> int:
        """Number of parameters ``p``."""

    @property
    @abstractmethod
    def norm_bound(self) -> float:
        """``theta_bar``: the largest Euclidean norm of a member."""

    @property
    @abstractmethod
    def diameter(self) -> float:
        """The largest distance between two members."""

    @property
    @abstractmethod
    def center(self) -> NDArray[np.float64]:
        """A member at the centre of the set, shape ``(p,)`` (a natural ``theta_hat_0``)."""

    @abstractmethod
    def support(self, phi: NDArray[np.float64]) -> NDArray[np.float64]:
        """Support function, row-wise.

        Args:
            phi: Row coefficients, shape ``(d, p)`` (or ``(p,)``).

        Returns:
            ``max over theta in Theta of phi_i^T theta``, shape ``(d,)`` (or scalar).
        """

    @abstractmethod
    def bounding_box(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(lower, upper)``, each shape ``(p,)``: the smallest box containing the set."""

    @abstractmethod
    def project(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """The member nearest ``theta`` (Euclidean), shape ``(p,)``. Non-expansive: for any member
        ``t``, ``||t - project(x)|| <= ||t - x||``, so a certificate around ``x`` holds around its projection."""

    def farthest_distance(self, theta: NDArray[np.float64]) -> float:
        """``max over t in Theta of ||t - theta||``: how far the true parameters can be from ``theta`` when all one
        knows is that they lie in the set (what an estimator restarted at ``theta`` can certify). This default is
        :attr:`diameter`, valid for a member ``theta``; the sets below give the exact value for any ``theta``."""
        return self.diameter

    @abstractmethod
    def contains(self, theta: ArrayLike, tol: float = 1e-12) -> bool:
        """Whether ``theta`` (shape ``(p,)``) lies in the set, up to ``tol``."""

    @abstractmethod
    def describe(self) -> str:
        """A short human description, used in error messages."""
