r"""The transported-set certificate: where ``theta - theta_hat_k`` can be, not only how far.

With exact data the ICL error obeys :math:`\tilde\theta_{k+1} = A_k\tilde\theta_k`
(:mod:`iclsafe.estimator.icl`), so

.. math::  \theta - \hat\theta_k \in \Phi_k(\Theta - \hat\theta_0) + \mathcal B(\epsilon_k),
           \qquad \Phi_k = A_{k-1}\cdots A_0,

where the ball of radius ``epsilon_k`` (the *allowance*) holds what floating point adds: the
accumulated data and update rounding (the same recursion as the floor of ``theta_UB``) and
the rounding of ``Phi_k`` itself. For a row ``phi`` this gives the bound

.. math::
    \phi^T\theta \le b_T(\phi) := \phi^T\hat\theta_k + \sigma_\Theta(\Phi_k^T\phi) - \phi^T\Phi_k\hat\theta_0 + \|\phi\|\epsilon_k .

**Never looser than eq. 17.** With ``theta_hat_0`` in ``Theta``,
:math:`\sigma_\Theta(\Phi_k^T\phi) - \phi^T\Phi_k\hat\theta_0 = \max_{\theta\in\Theta}(\Phi_k^T\phi)^T(\theta - \hat\theta_0)
\le \|\Phi_k^T\phi\|\,\bar\vartheta \le \|\phi\|\,\|\Phi_k\|\,\bar\vartheta`, and
:math:`\|\Phi_k\| \le \prod_j \|A_j\| \le \prod_j e^{-k_{CL}\lambda_{min,j} h}`, while
:math:`\tilde\theta_{UB,k} = \bar\vartheta\prod_j e^{-k_{CL}\lambda_{min,j}h} + F_k` with ``F_k`` the
floor part, which is the first part of ``epsilon_k``. So ``b_T(phi) <= phi^T theta_hat + ||phi|| theta_UB``
up to the ``Phi`` rounding term (relative ``8 p eps`` per step of ``||Phi||``); the filter takes
the minimum of both and of ``sigma_Theta(phi)``, every one a valid bound. It is much tighter
along well-excited directions (``Phi_k^T phi`` small) while others are still unknown.

**O(p^2) per row and step.** ``A`` is fixed between samples: ``A = V diag(e) V^T``, so
``Phi_k = V diag(e^n) V^T Phi_s`` with ``Phi_s`` the product at the last sample and ``n`` the
steps since; ``Phi_k^T phi = W^T (e^n * (V^T phi))`` with ``W = V^T Phi_s`` kept from the sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..parameters import ParameterSet


@dataclass(frozen=True)
class TransportedSet:
    """``theta - theta_hat_k in Phi_k (Theta - theta_hat_0) + B(allowance)``, with ``Phi_k`` on the eigenbasis of the last sample.

    Attributes:
        basis: ``V``, eigenvectors of ``S`` at the last sample, shape ``(p, p)``.
        decay: Per-step factors ``e^{-k_CL l_i h}`` on that basis, shape ``(p,)``.
        steps: Steps ``n`` since the last sample.
        anchor: ``W = V^T Phi_s``, shape ``(p, p)``.
        theta_hat_0: The estimate the transport starts from (``Theta - theta_hat_0``), shape ``(p,)``.
        allowance: ``epsilon_k >= 0``, the rounding ball.
    """

    basis: NDArray[np.float64]
    decay: NDArray[np.float64]
    steps: int
    anchor: NDArray[np.float64]
    theta_hat_0: NDArray[np.float64]
    allowance: float

    @classmethod
    def identity(cls, theta_hat_0: NDArray[np.float64]) -> "TransportedSet":
        """``Phi = I``: before any data, ``theta - theta_hat_0 in Theta - theta_hat_0``."""
        p = theta_hat_0.size
        return cls(np.eye(p), np.ones(p), 0, np.eye(p), theta_hat_0.copy(), 0.0)

    def matrix(self) -> NDArray[np.float64]:
        """``Phi_k``, shape ``(p, p)`` (O(p^3); the bounds use :meth:`transport`)."""
        return (self.basis * self.decay**self.steps) @ self.anchor

    def transport(self, phi: NDArray[np.float64]) -> NDArray[np.float64]:
        """``Phi_k^T phi_i`` for each row, shape ``(d, p)`` for ``phi`` of shape ``(d, p)``."""
        return ((phi @ self.basis) * self.decay**self.steps) @ self.anchor

    def excursion(self, phi: NDArray[np.float64], parameter_set: ParameterSet) -> NDArray[np.float64]:
        """``max phi_i^T (theta - theta_hat_k)`` over the set, per row: ``sigma(Phi^T phi) - phi^T Phi theta_hat_0 + ||phi|| eps``."""
        moved = self.transport(phi)
        return parameter_set.support(moved) - moved @ self.theta_hat_0 + np.sqrt((phi * phi).sum(axis=1)) * self.allowance

    def deviation(self, parameter_set: ParameterSet) -> NDArray[np.float64]:
        """``max |theta_j - theta_hat_j|`` over the set, per coordinate, shape ``(p,)``."""
        p = self.theta_hat_0.size
        eye = np.eye(p)
        return np.maximum(self.excursion(eye, parameter_set), self.excursion(-eye, parameter_set))


def transported_bound(
    phi: NDArray[np.float64],
    parameter_set: ParameterSet,
    theta_hat: NDArray[np.float64],
    theta_ub: float,
    transported: TransportedSet,
) -> NDArray[np.float64]:
    """``min(sigma_Theta(phi), eq. 17, phi^T theta_hat + excursion)`` per row (module docstring); shape ``(d,)``."""
    robust = parameter_set.support(phi)
    paper = phi @ theta_hat + np.sqrt((phi * phi).sum(axis=1)) * theta_ub
    transported_term = phi @ theta_hat + transported.excursion(phi, parameter_set)
    return np.minimum(robust, np.minimum(paper, transported_term))
