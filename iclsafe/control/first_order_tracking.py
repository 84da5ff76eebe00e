"""Tracking for first-order (paper-form) plants: the paper's eq. 25."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..dynamics import Dynamics
from ..exceptions import ConfigurationError
from .controller import ReferenceTracking
from .reference import Reference


class FirstOrderTracking(ReferenceTracking):
    r"""``u = g^+(xdot_d - K e - Y theta)``, ``e = x - x_d``; with ``g = I`` this is eq. 25.

    Args:
        reference: Desired state ``x_d(t)``.
        gain: ``K > 0`` [1/s] (scalar or per state).
    """

    def __init__(self, reference: Reference, gain: float | NDArray[np.float64]) -> None:
        k = np.asarray(gain, dtype=float)
        if np.any(k <= 0) or not np.all(np.isfinite(k)):
            raise ConfigurationError(f"tracking gain K must be positive and finite, got {gain!r}")
        super().__init__(reference)
        self.gain = k

    def compute(self, dynamics: Dynamics, t: float, q, v, theta, k=None):  # type: ignore[no-untyped-def]
        r = self.sample(t, k)
        command = r.velocity - self.gain * (q - r.position)
        return dynamics.inverse_dynamics(command, theta), r.position
