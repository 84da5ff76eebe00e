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

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from .._borrow import borrow
from .._jit import jit
from .._linalg import dot, vm_into
from ..parameters import ParameterSet


@jit
def decayed(decay, steps):  # type: ignore[no-untyped-def]
    """``e^n``: ``decay ** steps`` per entry, shape ``(p,)``, for an integer ``steps >= 0`` (``x * x`` for 2, the C
    library's ``pow`` for 3 and more).

    The one implementation both paths use, the compiled step and Python's: NumPy's own ``**`` takes a vectorised
    ``pow`` on CPUs that have one (AVX-512), whose last bit can differ from the C library's, so the two paths would
    part after the first step with ``steps >= 3``."""
    out = np.empty(decay.size)
    for j in range(decay.size):
        if steps == 0:
            out[j] = 1.0
        elif steps == 1:
            out[j] = decay[j]
        elif steps == 2:
            out[j] = decay[j] * decay[j]
        else:
            out[j] = math.pow(decay[j], float(steps))
    return out


@jit
def transport_rows(basis, decay_n, anchor, phi):  # type: ignore[no-untyped-def]
    """``Phi_k^T phi_i = W^T (e^n * (V^T phi_i))`` per row of ``phi`` ``(d, p)`` (``decay_n = e^n``, ``anchor = W``).

    Row by row through :func:`~iclsafe._linalg.vm_into` (the numbers of ``mm(mm(phi, basis) * decay_n, anchor)``,
    without its two temporaries)."""
    basis, decay_n, anchor, phi = borrow((basis, decay_n, anchor, phi))
    d, p = phi.shape
    out = np.empty((d, anchor.shape[1]))
    t = np.empty(p)
    for i in range(d):
        vm_into(phi[i], basis, t)
        t *= decay_n
        vm_into(t, anchor, out[i])
    return out


@jit
def excursion_rows(support_moved, moved, theta_hat_0, phi, allowance):  # type: ignore[no-untyped-def]
    """``sigma_Theta(Phi^T phi_i) - (Phi^T phi_i)^T theta_hat_0 + ||phi_i|| epsilon`` per row, from the support values
    ``support_moved`` of the transported rows ``moved = Phi^T phi``: ``max phi_i^T (theta - theta_hat_k)`` over the set."""
    out = np.empty(phi.shape[0])
    for i in range(phi.shape[0]):
        out[i] = support_moved[i] - dot(moved[i], theta_hat_0)
        norm = 0.0
        for j in range(phi.shape[1]):
            norm += phi[i, j] * phi[i, j]
        out[i] += math.sqrt(norm) * allowance
    return out


@jit
def adaptive_bound(robust, phi, theta_hat, theta_ub, excursion, use_excursion):  # type: ignore[no-untyped-def]
    """``min(sigma_Theta(phi_i), phi_i^T theta_hat + ||phi_i|| theta_UB[, phi_i^T theta_hat + excursion_i])`` per row
    (eq. 17, and the transported set with ``use_excursion``); ``robust = sigma_Theta(phi)``. A non-finite result is
    replaced by the robust bound."""
    d = phi.shape[0]
    out = np.empty(d)
    for i in range(d):
        base = dot(phi[i], theta_hat)
        norm = 0.0
        for j in range(phi.shape[1]):
            norm += phi[i, j] * phi[i, j]
        paper = base + math.sqrt(norm) * theta_ub
        value = min(robust[i], paper)
        if use_excursion:
            value = min(value, base + excursion[i])
        out[i] = value if math.isfinite(value) else robust[i]  # a non-finite bound: the robust one
    return out


@jit
def narrowed_deviation(deviation, lower, spread, theta_hat, ref, box_lower):  # type: ignore[no-untyped-def]
    """Narrow a context's per-coordinate ``deviation`` and ``lower`` corner around ``ref`` by the transported set:
    ``|theta_j - ref_j| <= spread_j + |theta_hat_j - ref_j|`` with ``spread`` = :meth:`TransportedSet.deviation`;
    unchanged when one of those is not finite."""
    p = theta_hat.size
    moved = np.empty(p)
    for j in range(p):
        moved[j] = spread[j] + abs(theta_hat[j] - ref[j])
        if not math.isfinite(moved[j]):
            return deviation, lower
    for j in range(p):
        deviation[j] = min(deviation[j], moved[j])
        lower[j] = max(lower[j], max(box_lower[j], ref[j] - deviation[j]))
    return deviation, lower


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
        return (self.basis * decayed(self.decay, self.steps)) @ self.anchor

    def transport(self, phi: NDArray[np.float64]) -> NDArray[np.float64]:
        """``Phi_k^T phi_i`` for each row, shape ``(d, p)`` for ``phi`` of shape ``(d, p)``."""
        return transport_rows(self.basis, decayed(self.decay, self.steps), self.anchor, np.ascontiguousarray(phi, dtype=float))

    def excursion(self, phi: NDArray[np.float64], parameter_set: ParameterSet) -> NDArray[np.float64]:
        """``max phi_i^T (theta - theta_hat_k)`` over the set, per row: ``sigma(Phi^T phi) - phi^T Phi theta_hat_0 + ||phi|| eps``."""
        phi = np.ascontiguousarray(phi, dtype=float)
        moved = self.transport(phi)
        return excursion_rows(np.asarray(parameter_set.support(moved), dtype=float), moved, self.theta_hat_0, phi, float(self.allowance))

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
    phi = np.ascontiguousarray(phi, dtype=float)
    robust = np.asarray(parameter_set.support(phi), dtype=float)
    return adaptive_bound(robust, phi, np.asarray(theta_hat, dtype=float), float(theta_ub), transported.excursion(phi, parameter_set), True)
