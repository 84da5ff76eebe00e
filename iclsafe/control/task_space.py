"""Computed-torque tracking of a task-space (site) reference on a MuJoCo model."""

from __future__ import annotations

import numpy as np

from .._jit import jit
from .._linalg import mm, mv
from ..barriers import SitePosition
from ..dynamics import Dynamics, EulerLagrangeDynamics
from ..exceptions import ConfigurationError
from .controller import ReferenceTracking
from .reference import Reference


@jit
def task_space_command(J, Jdot, v, p, position, velocity, acceleration, kp, kd, damping):  # type: ignore[no-untyped-def]
    """``qddot_cmd = J^T (J J^T + mu^2 I)^{-1} (a - Jdot v)`` with ``a = acc_d + kd (vel_d - J v) + kp (pos_d - p)``
    (:class:`TaskSpaceComputedTorque`); ``J``, ``Jdot`` ``(k, nv)``, shape ``(nv,)``."""
    k = J.shape[0]
    Jv, Jdot_v = mv(J, v), mv(Jdot, v)
    a = np.empty(k)
    for i in range(k):
        a[i] = acceleration[i] + kd * (velocity[i] - Jv[i]) + kp * (position[i] - p[i]) - Jdot_v[i]
    JJt = mm(J, np.ascontiguousarray(J.T))
    for i in range(k):
        JJt[i, i] += damping * damping
    return mv(np.ascontiguousarray(J.T), np.linalg.solve(JJt, a))


class TaskSpaceComputedTorque(ReferenceTracking):
    r"""Track a site reference ``p_d(t)`` in some world axes:

    .. math::
        a = \ddot p_d + K_d(\dot p_d - J\dot q) + K_p(p_d - p),\qquad
        \ddot q_{cmd} = J^T (J J^T + \mu^2 I)^{-1} (a - \dot J\dot q),

    then ``u = B^+ [s (Mbar qddot_cmd + cbar) + D qdot]`` with the given ``theta``
    (damped least squares keeps the command bounded near singular configurations).

    Args:
        reference: ``p_d(t)`` in the chosen axes.
        site: Site name.
        axes: World axes of the task, e.g. ``"xz"``.
        kp, kd: Gains [1/s^2], [1/s].
        damping: ``mu`` of the damped least squares [m].
    """

    def __init__(self, reference: Reference, site: str, axes: str, kp: float, kd: float, damping: float = 1e-3) -> None:
        if not (kp > 0 and kd > 0 and damping >= 0):
            raise ConfigurationError(f"need kp > 0, kd > 0, damping >= 0; got {kp!r}, {kd!r}, {damping!r}")
        super().__init__(reference)
        self.coordinates = SitePosition(site, axes)
        self.kp, self.kd, self.damping = float(kp), float(kd), float(damping)
        self._bound_to: object | None = None

    def compute(self, dynamics: Dynamics, t: float, q, v, theta, k=None):  # type: ignore[no-untyped-def]
        if not isinstance(dynamics, EulerLagrangeDynamics):
            raise ConfigurationError("TaskSpaceComputedTorque needs a MuJoCo model (EulerLagrangeDynamics)")
        if self._bound_to is not dynamics.model:
            self.coordinates.bind(dynamics.model)
            self._bound_to = dynamics.model
        p, J, Jdot = dynamics.kinematics(self.coordinates)  # shared with the barrier rows of the same site
        r = self.sample(t, k)
        qddot = task_space_command(
            J, Jdot, np.asarray(v, dtype=float), p, r.position, r.velocity, r.acceleration, self.kp, self.kd, self.damping,
        )
        return dynamics.inverse_dynamics(qddot, theta), r.position
