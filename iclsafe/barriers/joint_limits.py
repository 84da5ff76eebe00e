"""Joint-limit barriers read from an MJCF's joint ranges."""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from ..exceptions import ConfigurationError, ModelError
from .barrier_set import BarrierSet
from .class_k import ClassK, Linear
from .joint_positions import JointPositions
from .half_plane import HalfPlane


def joint_limit_barriers(
    model: mujoco.MjModel,
    joints: Sequence[str],
    *,
    margin: float = 0.0,
    gamma: ClassK | None = None,
    lift_gain: float = 1.0,
) -> BarrierSet:
    """Two barriers per joint, ``q_j - (hi_j - margin) <= 0`` and ``(lo_j + margin) - q_j <= 0``.

    The barriers keep each joint strictly inside its MJCF ``range``, so MuJoCo's own
    limit constraint (which would add a force outside the declared form) never acts.

    Args:
        model: The MJCF (only joint ranges are read).
        joints: Hinge or slide joints with a ``range``.
        margin: Distance kept from each limit [rad or m], ``>= 0``.
        gamma, lift_gain: As in :class:`BarrierSet`.

    Raises:
        ModelError: A joint does not exist or has no range.
    """
    if not (np.isfinite(margin) and margin >= 0):
        raise ConfigurationError(f"margin must be >= 0, got {margin!r}")
    barriers = []
    for name in joints:
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            raise ModelError(f"joint {name!r} does not exist in the model")
        lo, hi = (float(x) for x in model.jnt_range[jid])
        if not model.jnt_limited[jid] or hi <= lo:
            raise ModelError(f"joint {name!r} has no range in the MJCF; add range=\"lo hi\" to use joint-limit barriers")
        if hi - lo <= 2 * margin:
            raise ConfigurationError(f"margin {margin} leaves no room inside the range [{lo}, {hi}] of joint {name!r}")
        k = len(joints)
        j = list(joints).index(name)
        e = np.zeros(k)
        e[j] = 1.0
        barriers.append(HalfPlane(e, hi - margin, name=f"{name}_max"))
        barriers.append(HalfPlane(-e, -(lo + margin), name=f"{name}_min"))
    return BarrierSet(barriers, JointPositions(list(joints)), gamma=gamma or Linear(1.0), lift_gain=lift_gain)
