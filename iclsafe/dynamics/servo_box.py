"""The input box of force-limited servos, which moves with the state (:class:`ServoForceBox`)."""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from ._dynamics_kernels import servo_box


class ServoForceBox:
    """The controls of force-limited servos whose force MuJoCo does not clip, at a state: a servo's force is ``gain
    ctrl + b0 + b1 length + b2 velocity`` (``length``, ``velocity`` of its transmission), clipped to its
    ``forcerange`` ``[f_lo, f_hi]``; it stays unclipped for ``ctrl`` in ``((f_lo - bias) / gain, (f_hi - bias) / gain)``
    (``gain > 0``), which :meth:`narrow` intersects with the static box, per step, kept ``SERVO_FORCE_INSET`` of
    ``f_hi - f_lo + |bias|`` inside each limit (at a limit MuJoCo drops the servo's velocity derivative from
    implicitfast's inertia: :func:`~iclsafe.dynamics._dynamics_kernels.servo_box`).

    Where the state already leaves no control inside ``forcerange`` (the bias alone is beyond it) the box is the one
    control of the static box nearest to it: MuJoCo then clips the force whatever the input, and the step is outside
    the declared form (the estimator's self-check sees it).
    """

    def __init__(self, model: mujoco.MjModel) -> None:
        servo = (model.actuator_biastype == int(mujoco.mjtBias.mjBIAS_AFFINE)) & model.actuator_forcelimited.astype(bool)
        self.actuators = np.flatnonzero(servo).astype(np.int64)
        self.gain = model.actuator_gainprm[self.actuators, 0].astype(float)
        self.bias = model.actuator_biasprm[self.actuators, :3].astype(float)
        self.force_lower = model.actuator_forcerange[self.actuators, 0].astype(float)
        self.force_upper = model.actuator_forcerange[self.actuators, 1].astype(float)

    def narrow(self, data: mujoco.MjData, lower: NDArray[np.float64], upper: NDArray[np.float64],
               out_lower: NDArray[np.float64], out_upper: NDArray[np.float64]) -> None:
        """Into ``out_lower``, ``out_upper`` ``(nu,)``: the static box ``[lower, upper]`` with every force-limited
        servo's interval intersected, at ``data``'s ``actuator_length`` and ``actuator_velocity`` (after
        ``mj_fwdPosition`` and ``mj_fwdVelocity``)."""
        servo_box(self.actuators, self.gain, self.bias, self.force_lower, self.force_upper, data.actuator_length,
                  data.actuator_velocity, lower, upper, out_lower, out_upper)
