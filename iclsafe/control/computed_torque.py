"""Computed-torque tracking of a configuration-space reference."""

from __future__ import annotations

import math
import numbers

import numpy as np
from numpy.typing import NDArray

from ..dynamics import Dynamics
from ..exceptions import ConfigurationError
from .controller import ReferenceTracking
from .reference import Reference


class ComputedTorque(ReferenceTracking):
    r"""``u = B^+ [s (Mbar qddot_cmd + cbar) + D qdot]`` with
    :math:`\ddot q_{cmd} = \ddot q_d + K_d(\dot q_d - \dot q) + K_p(q_d - q)`.

    With the true parameters the tracking error obeys
    :math:`\ddot e + K_d\dot e + K_p e = 0`; with an estimate it is only approximately so,
    which is why the safety filter must not rely on it.

    Args:
        reference: Desired configuration ``q_d(t)`` (shape ``(nq,)``).
        kp: Position gain [1/s^2] (scalar or per coordinate).
        kd: Velocity gain [1/s].
        error_limit: If given, the position error ``q_d - q`` is clipped to ``+-error_limit`` per coordinate [rad
            or m] before ``K_p`` multiplies it (a saturated PD): far from the reference, e.g. after the safety
            filter has held the robot back, it returns at about ``K_p error_limit / K_d`` instead of slamming
            towards it with an acceleration ``K_p |q_d - q|``. ``None``: no limit.
    """

    def __init__(
        self, reference: Reference, kp: float | NDArray[np.float64], kd: float | NDArray[np.float64], *,
        error_limit: float | None = None,
    ) -> None:
        kp_a, kd_a = np.asarray(kp, dtype=float), np.asarray(kd, dtype=float)
        if np.any(kp_a <= 0) or np.any(kd_a <= 0) or not (np.all(np.isfinite(kp_a)) and np.all(np.isfinite(kd_a))):
            raise ConfigurationError(f"kp and kd must be positive and finite, got kp={kp!r} kd={kd!r}")
        if error_limit is not None and (
            isinstance(error_limit, bool) or not isinstance(error_limit, numbers.Real) or not (math.isfinite(error_limit) and error_limit > 0)
        ):
            raise ConfigurationError(f"error_limit must be positive and finite (or None), got {error_limit!r}")
        super().__init__(reference)
        self.kp = kp_a
        self.kd = kd_a
        self.error_limit = None if error_limit is None else float(error_limit)

    def compute(self, dynamics: Dynamics, t: float, q, v, theta, k=None):  # type: ignore[no-untyped-def]
        r = self.sample(t, k)
        error = r.position - q
        if self.error_limit is not None:
            error = np.clip(error, -self.error_limit, self.error_limit)
        command = r.acceleration + self.kd * (r.velocity - v) + self.kp * error
        return dynamics.inverse_dynamics(command, theta), r.position
