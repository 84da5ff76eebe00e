"""Coordinate maps ``y = y(q)`` that MuJoCo-model barriers are written in.

A barrier ``h(y)`` on a MuJoCo model needs, at every step, the point ``y``, its
Jacobian ``J = dy/dq`` and the drift ``Jdot qdot``, so that
``hdot = dh^T J qdot`` and ``hddot = dh^T (J qddot + Jdot qdot) + (J qdot)^T d2h (J qdot)``.
They are evaluated on the controller's *nominal* model (kinematics do not depend on
the unknown mass or damping).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

import mujoco
import numpy as np
from numpy.typing import NDArray

from ..exceptions import ConfigurationError, ModelError

_AXES = {"x": 0, "y": 1, "z": 2}


class Coordinates(ABC):
    """A smooth map from the configuration ``q`` of a MuJoCo model to ``y in R^k``.

    Call :meth:`bind` once with the model, then :meth:`evaluate` every step with
    data whose position- and velocity-dependent quantities are up to date
    (``mj_fwdPosition`` and ``mj_fwdVelocity`` or ``mj_forward``).
    """

    dim: int

    @abstractmethod
    def bind(self, model: mujoco.MjModel) -> None:
        """Resolve names to ids; raise :class:`~iclsafe.exceptions.ModelError` if they do not exist."""

    @abstractmethod
    def evaluate(
        self, model: mujoco.MjModel, data: mujoco.MjData
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``(y, J, Jdot_qdot)`` with shapes ``(k,)``, ``(k, nv)``, ``(k,)``.

        The arrays may be buffers owned by this object, valid until the next call.
        """

    @abstractmethod
    def describe(self) -> str:
        """Short label for messages and recordings."""


def _names(model: mujoco.MjModel, obj: mujoco.mjtObj, count: int) -> list[str]:
    return [mujoco.mj_id2name(model, obj, i) or f"<unnamed {i}>" for i in range(count)]


class SitePosition(Coordinates):
    """World position of a site, restricted to some axes (task-space barriers).

    Args:
        site: Site name in the MJCF.
        axes: World axes to keep, e.g. ``"xy"`` for a planar point mass or ``"xz"``
            for an arm in the vertical x-z plane.
    """

    def __init__(self, site: str, axes: str = "xy") -> None:
        if not axes or any(a not in _AXES for a in axes) or len(set(axes)) != len(axes):
            raise ConfigurationError(f"axes must be distinct letters from 'xyz', got {axes!r}")
        self.site = site
        self.axes = axes
        self.dim = len(axes)
        rows = [_AXES[a] for a in axes]
        step = rows[1] - rows[0] if len(rows) > 1 else 1
        if step > 0 and rows == list(range(rows[0], rows[-1] + 1, step)):
            self._rows: slice | NDArray[np.int_] = slice(rows[0], rows[-1] + 1, step)  # a view, no copy
        else:
            self._rows = np.array(rows)
        self._site_id = -1
        self._body_id = -1

    def bind(self, model: mujoco.MjModel) -> None:
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, self.site)
        if sid < 0:
            raise ModelError(
                f"site {self.site!r} does not exist in the model; sites: {_names(model, mujoco.mjtObj.mjOBJ_SITE, model.nsite)}"
            )
        self._site_id = sid
        self._body_id = int(model.site_bodyid[sid])
        self._jacp = np.zeros((3, model.nv))
        self._jacp_dot = np.zeros((3, model.nv))
        self._y = np.zeros(self.dim)

    def evaluate(
        self, model: mujoco.MjModel, data: mujoco.MjData
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        mujoco.mj_jacSite(model, data, self._jacp, None, self._site_id)
        position = data.site_xpos[self._site_id]
        mujoco.mj_jacDot(model, data, self._jacp_dot, None, position, self._body_id)
        rows = self._rows
        self._y[:] = position[rows]
        return self._y, self._jacp[rows], self._jacp_dot[rows] @ data.qvel

    def describe(self) -> str:
        return f"site {self.site!r} ({self.axes})"


class JointPositions(Coordinates):
    """Positions of some hinge or slide joints (joint-space barriers, e.g. joint limits).

    Args:
        joints: Joint names, in the order of ``y``.
    """

    def __init__(self, joints: Sequence[str]) -> None:
        if isinstance(joints, str) or len(joints) == 0:
            raise ConfigurationError(f"joints must be a non-empty sequence of names, got {joints!r}")
        self.joints = tuple(joints)
        self.dim = len(self.joints)

    def bind(self, model: mujoco.MjModel) -> None:
        qadr, dadr = [], []
        for name in self.joints:
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
            if jid < 0:
                raise ModelError(
                    f"joint {name!r} does not exist in the model; joints: {_names(model, mujoco.mjtObj.mjOBJ_JOINT, model.njnt)}"
                )
            if int(model.jnt_type[jid]) not in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE)):
                raise ModelError(f"joint {name!r} is not a hinge or slide joint; joint barriers need scalar joints")
            qadr.append(int(model.jnt_qposadr[jid]))
            dadr.append(int(model.jnt_dofadr[jid]))
        self._qadr = np.array(qadr)
        self._J = np.zeros((self.dim, model.nv))
        self._J[np.arange(self.dim), dadr] = 1.0
        self._zero = np.zeros(self.dim)
        self._y = np.zeros(self.dim)

    def evaluate(
        self, model: mujoco.MjModel, data: mujoco.MjData
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        self._y[:] = data.qpos[self._qadr]
        return self._y, self._J, self._zero

    def describe(self) -> str:
        return f"joints {list(self.joints)}"
