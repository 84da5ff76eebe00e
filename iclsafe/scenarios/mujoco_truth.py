"""A compiled copy of an MJCF model with other true parameters (total mass, dampings of the uncertain joints)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

from .. import mjcf


def model_with_truth(source: str | Path, uncertain_joints: Sequence[str], theta: Sequence[float]) -> mujoco.MjModel:
    """Compile ``source`` and set its truth to ``theta = [s, d_1, ..., d_k]``.

    ``s`` is the total mass (every body's mass and inertia scaled together, ``mj_setTotalmass``), ``d_j``
    the damping of uncertain joint ``j``, as :meth:`~iclsafe.plants.MujocoPlant.set_true_parameter` does.
    """
    model = mjcf.load_model(source)
    values: NDArray[np.float64] = np.asarray(theta, dtype=float)
    mujoco.mj_setTotalmass(model, float(values[0]))
    model.dof_damping[mjcf.uncertain_dofs(model, uncertain_joints)] = values[1:]
    mujoco.mj_setConst(model, mujoco.MjData(model))
    return model


def joint_box(model: mujoco.MjModel) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The joint ranges of ``model`` (hinges and slides), shape ``(nq,)`` each: ``(-inf, inf)`` for a joint without a
    range (a continuous hinge)."""
    limited = model.jnt_limited.astype(bool)
    lo = np.where(limited, model.jnt_range[:, 0], -np.inf).astype(float)
    hi = np.where(limited, model.jnt_range[:, 1], np.inf).astype(float)
    return lo, hi
