"""The constraint row type shared by both plant forms, what the rows may assume, and the builder ABC."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray


class ConstraintRows(NamedTuple):
    r"""The barrier rows at one state, one row per barrier:

    .. math::  a_i^T u + \phi_i^T \theta + c_i \le 0, \qquad i = 1..d.

    ``theta`` is unknown; the safety filter replaces :math:`\phi_i^T\theta` by an upper
    bound ``theta_con_i`` (eq. 17) that holds for every ``theta`` it cannot exclude. A row
    that holds for the true ``theta`` and the applied ``u`` keeps barrier ``i`` safe over the
    next physics step of the plant as it is simulated (see the row builders).

    Attributes:
        a: Input coefficients, shape ``(d, m)``.
        phi: Coefficients of the unknown parameters, shape ``(d, p)``.
        c: Known part, shape ``(d,)``, including :attr:`remainder`.
        h: Position-level barrier values ``h_i`` (the paper's ``B_i``), shape ``(d,)``.
        psi: The function each row keeps nonpositive: ``psi_i = hdot_i + lambda h_i``
            for relative degree 2, ``h_i`` itself for relative degree 1. Shape ``(d,)``.
        y: The coordinates of every barrier set at this state, concatenated in
            order (for recording the point the barriers see), shape ``(sum k_s,)``.
        target: The most ``psi_i`` may be after the step (``T_i`` of the row builders): every
            row that holds keeps ``psi_i <= target_i`` and ``h_i <= 0`` after the step. Shape ``(d,)``.
        remainder: The part of ``c`` that bounds what the row's linear model leaves out
            over one step (curvature along the step, the inertia that does not scale with
            the mass), shape ``(d,)``, ``>= 0``. Zero for barriers linear in ``q`` when the
            parameters are known.
    """

    a: NDArray[np.float64]
    phi: NDArray[np.float64]
    c: NDArray[np.float64]
    h: NDArray[np.float64]
    psi: NDArray[np.float64]
    y: NDArray[np.float64]
    target: NDArray[np.float64]
    remainder: NDArray[np.float64]


@dataclass(frozen=True)
class BoundContext:
    """What the rows of one step may assume about the unknown parameters and the input.

    The safety filter makes it from its mode (robust, icl, oracle), the estimate and the
    certificate; the row builder linearises at :attr:`theta_ref` and bounds its
    remainders over every ``theta`` and ``u`` allowed here.

    Attributes:
        theta_ref: Where the rows are linearised, inside ``Theta``, shape ``(p,)``
            (robust: the centre of ``Theta``; icl: ``theta_hat`` projected into ``Theta``;
            oracle: the truth).
        deviation: ``|theta_j - theta_ref_j| <= deviation_j`` for every ``theta`` the filter
            cannot exclude, shape ``(p,)``.
        deviation_norm: ``||theta - theta_ref|| <= deviation_norm`` for the same ``theta``.
        theta_lower: A lower bound on each parameter over the same set, shape ``(p,)``
            (the mass must stay positive).
        u_lower, u_upper: The inputs the rows must hold for, shape ``(m,)``: the actuator
            limits intersected with the filter's trust region.
        u_ref: A reference input inside ``[u_lower, u_upper]`` (the trust region's centre).
    """

    theta_ref: NDArray[np.float64]
    deviation: NDArray[np.float64]
    deviation_norm: float
    theta_lower: NDArray[np.float64]
    u_lower: NDArray[np.float64]
    u_upper: NDArray[np.float64]
    u_ref: NDArray[np.float64]

    @property
    def u_spread(self) -> NDArray[np.float64]:
        """``max |u_i - u_ref_i|`` over ``[u_lower, u_upper]``, shape ``(m,)`` (``inf`` if unbounded)."""
        return np.maximum(self.u_upper - self.u_ref, self.u_ref - self.u_lower)


class RowBuilder(ABC):
    """Builds the constraint rows of a fixed list of barrier sets, at the last ``Dynamics.update``.

    Made by :meth:`iclsafe.dynamics.Dynamics.bind`; the closed loop holds it and the safety
    filter calls :meth:`rows` (again, with a wider input set, when its trust region was too small).

    Attributes:
        names: Name of each row's barrier, in order.
        uncertified: Names of curved barriers whose derivative bounds are estimates only.
    """

    names: tuple[str, ...]
    uncertified: tuple[str, ...] = ()

    @property
    def n_rows(self) -> int:
        return len(self.names)

    @abstractmethod
    def rows(self, context: BoundContext) -> ConstraintRows:
        """The rows at the current state, sound for every ``theta`` and ``u`` that ``context`` allows."""
