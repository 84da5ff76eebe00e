"""World position of a site (task-space barriers)."""

from __future__ import annotations

import mujoco
import numpy as np
from numpy.typing import NDArray

from .coordinates import PointOnChain


class SitePosition(PointOnChain):
    """World position of a site, restricted to some axes (task-space barriers).

    Args:
        site: Site name in the MJCF.
        axes: World axes to keep, e.g. ``"xy"`` for a planar point mass or ``"xz"``
            for an arm in the vertical x-z plane.
    """

    def __init__(self, site: str, axes: str = "xy") -> None:
        super().__init__(axes)
        self.site = site
        self._site_id = -1

    def bind(self, model: mujoco.MjModel) -> None:
        from ..exceptions import ModelError
        from ..mjcf import names

        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, self.site)
        if sid < 0:
            raise ModelError(
                f"site {self.site!r} does not exist in the model; sites: {names(model, mujoco.mjtObj.mjOBJ_SITE, model.nsite)}"
            )
        self._site_id = sid
        self._body_id = int(model.site_bodyid[sid])
        self._bind_chain(model)

    def _position(self, data: mujoco.MjData) -> NDArray[np.float64]:
        return data.site_xpos[self._site_id]

    def _jacobian(self, model: mujoco.MjModel, data: mujoco.MjData, jacp: NDArray[np.float64]) -> None:
        mujoco.mj_jacSite(model, data, jacp, None, self._site_id)

    def describe(self) -> str:
        return f"site {self.site!r} ({self.axes})"

    def share_key(self) -> object:
        return ("site", self.site, self.axes)
