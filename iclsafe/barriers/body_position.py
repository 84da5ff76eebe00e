"""World position of a body's origin (task-space barriers without adding a site to the MJCF)."""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from .coordinates import PointOnChain


class BodyPosition(PointOnChain):
    """World position of a body's frame origin, restricted to some axes.

    Args:
        body: Body name in the MJCF.
        axes: World axes to keep, e.g. ``"xz"``.
    """

    def __init__(self, body: str, axes: str = "xy") -> None:
        super().__init__(axes)
        self.body = body

    def bind(self, model: mujoco.MjModel) -> None:
        from ..exceptions import ModelError
        from ..mjcf import names

        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, self.body)
        if bid <= 0:
            what = "is the world body (it never moves)" if bid == 0 else "does not exist in the model"
            raise ModelError(
                f"body {self.body!r} {what}; bodies: {names(model, mujoco.mjtObj.mjOBJ_BODY, model.nbody)[1:]}"
            )
        self._body_id = bid
        self._bind_chain(model)

    def _position(self, data: mujoco.MjData) -> NDArray[np.float64]:
        return data.xpos[self._body_id]

    def _jacobian(self, model: mujoco.MjModel, data: mujoco.MjData, jacp: NDArray[np.float64]) -> None:
        mujoco.mj_jacBody(model, data, jacp, None, self._body_id)

    def describe(self) -> str:
        return f"body {self.body!r} ({self.axes})"

    def share_key(self) -> object:
        return ("body", self.body, self.axes)
