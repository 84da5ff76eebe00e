"""The constraint row type shared by both plant forms."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray


class ConstraintRows(NamedTuple):
    r"""The barrier rows at one state, one row per barrier:

    .. math::  a_i^T u + \phi_i^T \theta + c_i \le 0, \qquad i = 1..d.

    ``theta`` is unknown; the safety filter replaces :math:`\phi_i^T\theta` by an upper
    bound ``theta_con_i`` (eq. 17) that holds for every ``theta`` it cannot exclude.

    Attributes:
        a: Input coefficients, shape ``(d, m)``.
        phi: Coefficients of the unknown parameters, shape ``(d, p)``.
        c: Known remainder, shape ``(d,)`` (``gamma(B)`` for the paper form, 0 for MuJoCo).
        h: Position-level barrier values ``h_i`` (the paper's ``B_i``), shape ``(d,)``.
        psi: The function each row keeps nonpositive: ``psi_i = hdot_i + lambda h_i``
            for relative degree 2, ``h_i`` itself for relative degree 1. Shape ``(d,)``.
        y: The coordinates of every barrier set at this state, concatenated in
            order (for recording the point the barriers see), shape ``(sum k_s,)``.
    """

    a: NDArray[np.float64]
    phi: NDArray[np.float64]
    c: NDArray[np.float64]
    h: NDArray[np.float64]
    psi: NDArray[np.float64]
    y: NDArray[np.float64]
