"""A MuJoCo simulation of an MJCF model: the truth."""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np
from numpy.typing import NDArray

from .. import mjcf
from ..exceptions import ConfigurationError, ModelError
from .plant import Plant


class MujocoPlant(Plant):
    """Steps the MJCF as written, true mass and damping included.

    Args:
        model: The compiled MJCF (this object keeps it; the controller works on its
            own nominal copy).
        uncertain_joints: The joints whose damping is a parameter, for :meth:`true_theta`.
    """

    def __init__(self, model: mujoco.MjModel, uncertain_joints: Sequence[str]) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        self.dt = float(model.opt.timestep)
        self.uncertain_joints = tuple([uncertain_joints] if isinstance(uncertain_joints, str) else uncertain_joints)
        limited = model.actuator_ctrllimited.astype(bool)
        self._lo = np.where(limited, model.actuator_ctrlrange[:, 0], -np.inf)
        self._hi = np.where(limited, model.actuator_ctrlrange[:, 1], np.inf)
        mujoco.mj_forward(model, self.data)

    @property
    def time(self) -> float:
        return float(self.data.time)

    def reset(self, q: NDArray[np.float64], v: NDArray[np.float64]) -> None:
        q = np.asarray(q, dtype=float)
        v = np.asarray(v, dtype=float)
        if q.shape != (self.model.nq,) or v.shape != (self.model.nv,):
            raise ConfigurationError(
                f"initial state must have q of shape ({self.model.nq},) and v of shape ({self.model.nv},), "
                f"got {q.shape} and {v.shape}"
            )
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = q
        self.data.qvel[:] = v
        mujoco.mj_forward(self.model, self.data)

    def state(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self.data.qpos.copy(), self.data.qvel.copy()

    def step(self, u: NDArray[np.float64]) -> NDArray[np.float64]:
        applied = np.minimum(np.maximum(u, self._lo), self._hi)
        self.data.ctrl[:] = applied
        mujoco.mj_step(self.model, self.data)
        if self.data.nefc:
            kinds = sorted({mujoco.mjtConstraint(int(t)).name.removeprefix("mjCNSTR_") for t in self.data.efc_type})
            raise ModelError(
                f"constraint forces became active at t={self.data.time:.4f} s ({', '.join(kinds)}): they are "
                "outside the declared Euler-Lagrange form, so the ICL data would no longer be exact; "
                "keep the state away from joint limits with barriers, or remove the limits"
            )
        return applied

    def true_theta(self) -> NDArray[np.float64]:
        return mjcf.true_parameters(self.model, self.uncertain_joints)
