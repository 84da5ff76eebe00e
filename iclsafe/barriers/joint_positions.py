"""Positions of some hinge or slide joints (joint-space barriers, e.g. joint limits)."""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ConfigurationError
from .coordinates import Coordinates, affine_bound


class JointPositions(Coordinates):
    """``y = (q_j1, ..., q_jk)``: affine in ``q`` (a selection), so barriers linear in ``y`` get exact rows.

    Args:
        joints: Joint names, in the order of ``y``.
    """

    affine = True

    def __init__(self, joints: Sequence[str]) -> None:
        from ..exceptions import ConfigurationError

        if isinstance(joints, str) or len(joints) == 0:
            raise ConfigurationError(f"joints must be a non-empty sequence of names, got {joints!r}")
        self.joints = tuple(joints)
        self.dim = len(self.joints)

    def bind(self, model: mujoco.MjModel) -> None:
        from ..exceptions import ModelError
        from ..mjcf import joint_names

        qadr, dadr = [], []
        for name in self.joints:
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise ModelError(f"joint {name!r} does not exist in the model; joints: {joint_names(model)}")
            if int(model.jnt_type[jid]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                raise ModelError(f"joint {name!r} is not a hinge or slide joint; joint barriers need scalar joints")
            qadr.append(int(model.jnt_qposadr[jid]))
            dadr.append(int(model.jnt_dofadr[jid]))
        self._qadr = np.array(qadr)
        self._J = np.zeros((self.dim, model.nv))
        self._J[np.arange(self.dim), dadr] = 1.0
        self._Jdot = np.zeros((self.dim, model.nv))
        self._y = np.zeros(self.dim)

    def evaluate(
        self, model: mujoco.MjModel, data: mujoco.MjData
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        self._y[:] = data.qpos[self._qadr]
        return self._y, self._J, self._Jdot

    def position(self, model: mujoco.MjModel, data: mujoco.MjData) -> NDArray[np.float64]:
        self._y[:] = data.qpos[self._qadr]
        return self._y

    def position_jacobian(self, model: mujoco.MjModel, data: mujoco.MjData) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        self._y[:] = data.qpos[self._qadr]
        return self._y, self._J

    def kinematic_bounds(
        self, model: mujoco.MjModel, data: mujoco.MjData, delta: NDArray[np.float64], *, over_step: bool = True
    ) -> tuple[float, float, float]:
        return affine_bound(self._J, delta), 0.0, 0.0

    def describe(self) -> str:
        return f"joints {list(self.joints)}"


def per_joint(value: ArrayLike, joints: Sequence[str], name: str, *, positive: bool) -> NDArray[np.float64]:
    """``value`` as one number per joint (shape ``(len(joints),)``): a scalar for all, or a sequence in the order of
    ``joints``; each finite and ``> 0`` (``positive``) or ``>= 0``.

    Raises:
        ConfigurationError: Not numbers, a wrong count, or a value out of range (the message names ``name``).
    """
    try:
        out = np.broadcast_to(np.asarray(value, dtype=float), (len(joints),)) if np.ndim(value) == 0 else np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigurationError(f"{name} must be a number or one number per joint, got {value!r}") from None
    in_range = out > 0 if positive else out >= 0
    if out.shape != (len(joints),) or not np.all(np.isfinite(out) & in_range):
        raise ConfigurationError(
            f"{name} must be {'> 0' if positive else '>= 0'} and finite, one for every joint or one per joint "
            f"({len(joints)} for {list(joints)}), got {value!r}"
        )
    return out
