r"""Upper bounds ``theta_con_i >= phi_i^T theta`` on the uncertain term of each row, and what the rows may assume.

Modes, for side-by-side comparison on one scenario:

- ``robust`` (eq. 13 generalised): :math:`\sigma_\Theta(\phi_i)`, the support function of
  the parameter set. Sound from the start, never less conservative.
- ``icl`` (eq. 17 generalised):
  :math:`\min\{\sigma_\Theta(\phi_i),\ \phi_i^T\hat\theta + \|\phi_i\|\tilde\theta_{UB}\}`.
  Sound because :math:`\|\theta - \hat\theta\| \le \tilde\theta_{UB}` (Lemma 1) and
  Cauchy-Schwarz; tends to :math:`\phi_i^T\theta` as the certificate decays.
- ``oracle``: :math:`\phi_i^T\theta_{true}`. A reference only, never deployable.

:func:`parameter_context` gives, per mode, the set of parameters the rows must hold for,
as the :class:`~iclsafe.dynamics.BoundContext` fields ``theta_ref``, ``deviation``,
``deviation_norm`` and ``theta_lower``.
"""

from __future__ import annotations

from enum import Enum

import numpy as np
from numpy.typing import NDArray

from .._jit import jit
from ..estimator.transported import adaptive_bound
from ..exceptions import ConfigurationError
from ..parameters import ParameterSet


class Mode(str, Enum):
    """How the filter bounds the uncertain term of each row."""

    ROBUST = "robust"
    ICL = "icl"
    ORACLE = "oracle"

    @classmethod
    def parse(cls, value: "str | Mode") -> "Mode":
        try:
            return cls(value)
        except ValueError:
            raise ConfigurationError(
                f"mode {value!r} is not one of {[m.value for m in cls]}"
            ) from None


def robust_bound(phi: NDArray[np.float64], parameter_set: ParameterSet) -> NDArray[np.float64]:
    """``sigma_Theta(phi_i)`` per row; ``phi`` shape ``(d, p)``, result ``(d,)``."""
    return parameter_set.support(phi)


def icl_bound(
    phi: NDArray[np.float64], parameter_set: ParameterSet, theta_hat: NDArray[np.float64], theta_ub: float
) -> NDArray[np.float64]:
    """``min(sigma_Theta(phi_i), phi_i^T theta_hat + ||phi_i|| theta_ub)`` per row (eq. 17)."""
    phi = np.ascontiguousarray(phi, dtype=float)
    robust = np.asarray(parameter_set.support(phi), dtype=float)
    return adaptive_bound(robust, phi, np.asarray(theta_hat, dtype=float), float(theta_ub), robust, False)


def oracle_bound(phi: NDArray[np.float64], theta_true: NDArray[np.float64]) -> NDArray[np.float64]:
    """``phi_i^T theta_true`` per row: the filter that knows the parameters."""
    return phi @ theta_true


def parameter_context(
    mode: Mode,
    parameter_set: ParameterSet,
    theta_hat: NDArray[np.float64],
    theta_ub: float,
    theta_true: NDArray[np.float64] | None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], float, NDArray[np.float64]]:
    """``(theta_ref, deviation, deviation_norm, theta_lower)`` for the rows of one step.

    - robust: the centre of ``Theta``, the largest distance of a member from it per coordinate and
      in norm (half the diameter), its lower corner;
    - icl: the centre of the box ``[lo, hi]`` that holds every member of ``Theta`` within ``theta_UB``
      of ``theta_hat``: with ``p = proj_Theta(theta_hat)`` (non-expansive, so each such member is within
      ``theta_UB`` of ``p``, in norm and so per coordinate), ``lo = max(lower, p - theta_UB)`` and
      ``hi = min(upper, p + theta_UB)`` with ``[lower, upper]`` the bounding box of ``Theta``; deviation
      ``(hi - lo) / 2`` per coordinate, norm ``min(theta_UB + ||ref - p||, ||deviation||, diameter / 2 +
      ||ref - centre||)`` (every member is within half the diameter of the centre), lower
      corner ``lo``. Before the first data (``theta_UB`` at least the diameter) this is the robust
      context, wherever ``theta_hat`` starts; once ``theta_UB`` is small and ``p`` inside ``Theta`` by
      more than it, it is ``p`` with deviation ``theta_UB``. (Centring on ``p`` instead would double
      the deviation on one side while ``theta_UB`` reaches past ``Theta``, and the rows' parameter
      remainder grows with its square.)
    - oracle: the truth, no deviation.
    """
    lower, upper = parameter_set.bounding_box()
    if mode is Mode.ORACLE:
        assert theta_true is not None
        return theta_true, np.zeros_like(theta_true), 0.0, theta_true
    if mode is Mode.ROBUST:
        return robust_context(parameter_set.center, lower, upper, float(parameter_set.diameter))
    nearest = np.asarray(parameter_set.project(theta_hat), dtype=float)
    return icl_context(nearest, lower, upper, float(theta_ub), parameter_set.center, float(parameter_set.diameter))


@jit
def robust_context(centre, box_lower, box_upper, diameter):  # type: ignore[no-untyped-def]
    """The robust context (:func:`parameter_context`): ``(centre, max(upper - centre, centre - lower), diameter / 2, lower)``."""
    deviation = np.maximum(box_upper - centre, centre - box_lower)
    return centre.copy(), deviation, 0.5 * diameter, box_lower.copy()


@jit
def icl_context(nearest, box_lower, box_upper, theta_ub, centre, diameter):  # type: ignore[no-untyped-def]
    """The icl context (:func:`parameter_context`) around ``nearest = proj_Theta(theta_hat)``: the centre of
    ``[max(lower, nearest - theta_UB), min(upper, nearest + theta_UB)]``, its half-widths, the norm bound, its lower corner."""
    lower = np.maximum(box_lower, nearest - theta_ub)
    upper = np.minimum(box_upper, nearest + theta_ub)
    ref = 0.5 * (lower + upper)
    deviation = 0.5 * (upper - lower)
    norm = min(
        theta_ub + np.sqrt(np.sum((ref - nearest) ** 2)), np.sqrt(np.sum(deviation**2)),
        0.5 * diameter + np.sqrt(np.sum((ref - centre) ** 2)),
    )
    return ref, deviation, norm, lower
