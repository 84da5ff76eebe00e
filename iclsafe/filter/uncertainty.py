r"""Upper bounds ``theta_con_i >= phi_i^T theta`` on the uncertain term of each row.

Modes, for side-by-side comparison on one scenario:

- ``robust`` (eq. 13 generalised): :math:`\sigma_\Theta(\phi_i)`, the support function of
  the parameter set. Sound from the start, never less conservative.
- ``icl`` (eq. 17 generalised):
  :math:`\min\{\sigma_\Theta(\phi_i),\ \phi_i^T\hat\theta + \|\phi_i\|\tilde\theta_{UB}\}`.
  Sound because :math:`\|\theta - \hat\theta\| \le \tilde\theta_{UB}` (Lemma 1) and
  Cauchy-Schwarz; tends to :math:`\phi_i^T\theta` as the certificate decays.
- ``oracle``: :math:`\phi_i^T\theta_{true}`. A reference only, never deployable.
"""

from __future__ import annotations

from enum import Enum

import numpy as np
from numpy.typing import NDArray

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
    adaptive = phi @ theta_hat + np.sqrt((phi * phi).sum(axis=1)) * theta_ub
    return np.minimum(parameter_set.support(phi), adaptive)


def oracle_bound(phi: NDArray[np.float64], theta_true: NDArray[np.float64]) -> NDArray[np.float64]:
    """``phi_i^T theta_true`` per row: the filter that knows the parameters."""
    return phi @ theta_true
