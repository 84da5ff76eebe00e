"""Joint-limit barriers read from an MJCF's joint ranges."""

from __future__ import annotations

from collections.abc import Sequence

from numpy.typing import ArrayLike

import mujoco
import numpy as np

from ..exceptions import ConfigurationError, ModelError
from .barrier_set import BarrierSet
from .class_k import ClassK, Linear
from .joint_positions import JointPositions, per_joint
from .half_plane import HalfPlane


def joint_limit_barriers(
    model: mujoco.MjModel,
    joints: Sequence[str],
    *,
    margin: float | ArrayLike = 0.0,
    gamma: ClassK | None = None,
    lift_gain: float = 1.0,
) -> BarrierSet:
    """Two barriers per joint, ``q_j - (hi_j - m_j - margin) <= 0`` and ``(lo_j + m_j + margin) - q_j <= 0``.

    The barriers keep each joint inside its MJCF ``range``, so MuJoCo's own limit constraint
    (which would add a force outside the declared form) never acts. MuJoCo activates that
    constraint already when a joint comes within the joint's MJCF ``margin`` ``m_j`` of a limit,
    so the barriers keep that much farther away, plus ``margin``.

    Args:
        model: The MJCF (joint ranges and margins are read).
        joints: Hinge or slide joints with a ``range``.
        margin: Distance kept from each limit beyond the MJCF's own margin [rad or m], ``>= 0``: one for every
            joint, or one per joint in the order of ``joints`` (shape ``(len(joints),)``; e.g. a finger's short
            range beside an arm's long ones).
        gamma, lift_gain: As in :class:`BarrierSet`.

    Raises:
        ModelError: A joint does not exist or has no range.
        ConfigurationError: The margins leave no room inside a range.
    """
    joints = list(joints)
    if len(set(joints)) != len(joints):
        raise ConfigurationError(f"joints must be distinct, got {joints}")
    margins = per_joint(margin, joints, "margin", positive=False)
    barriers = []
    for j, name in enumerate(joints):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            raise ModelError(f"joint {name!r} does not exist in the model")
        lo, hi = (float(x) for x in model.jnt_range[jid])
        if not model.jnt_limited[jid] or hi <= lo:
            raise ModelError(f"joint {name!r} has no range in the MJCF; add range=\"lo hi\" to use joint-limit barriers")
        keep = float(margins[j]) + max(float(model.jnt_margin[jid]), 0.0)
        if hi - lo <= 2 * keep:
            raise ConfigurationError(
                f"margin {float(margins[j]):g} (plus the joint's MJCF margin {float(model.jnt_margin[jid]):g}) leaves no room inside "
                f"the range [{lo}, {hi}] of joint {name!r}; give that joint a margin below {max(0.5 * (hi - lo) - max(float(model.jnt_margin[jid]), 0.0), 0.0):g}"
            )
        k = len(joints)
        e = np.zeros(k)
        e[j] = 1.0
        barriers.append(HalfPlane(e, hi - keep, name=f"{name}_max"))
        barriers.append(HalfPlane(-e, -(lo + keep), name=f"{name}_min"))
    return BarrierSet(barriers, JointPositions(joints), gamma=gamma or Linear(1.0), lift_gain=lift_gain)
