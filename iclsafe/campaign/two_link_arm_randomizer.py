"""Campaign episodes of the two-link arm."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .settings import DEFAULT_SOLVER
from .. import mjcf
from ..parameters import Box, ParameterSet
from ..scenarios import TWO_LINK_ARM_MODEL, Scenario, TwoLinkArmConfig, two_link_arm
from .episode import EpisodeSpec
from .mujoco_truth import joint_box, model_with_truth
from .randomizer import ScenarioRandomizer, episode_overrides


class TwoLinkArmRandomizer(ScenarioRandomizer):
    """The two-link arm: truth (mass scale, two dampings) and estimate in the config's box, a start anywhere in
    the joint ranges with the hand 1 cm inside the table, the wall and the disk and the joints 0.01 rad inside
    their barriers, the ellipse's phase and radii (x0.8 .. x1.2), optionally ``k_CL``."""

    name = "two_link_arm"
    margin = 0.01  # [m] and [rad]

    def __init__(self, config: TwoLinkArmConfig = TwoLinkArmConfig(), model: str | Path = TWO_LINK_ARM_MODEL) -> None:
        self.config = config
        self.model = model
        self._box = joint_box(mjcf.load_model(model))

    def parameter_set(self) -> ParameterSet:
        return Box(self.config.theta_lower, self.config.theta_upper)

    def configuration_box(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        return self._box[0].copy(), self._box[1].copy()

    def build(self, episode: EpisodeSpec, mode: str, solver: str = DEFAULT_SOLVER) -> Scenario:
        cfg = self.config
        config = replace(cfg, **episode_overrides(cfg, episode))
        model = model_with_truth(self.model, cfg.uncertain_joints, episode.theta_true)
        return two_link_arm(model, mode=mode, config=config, solver=solver)
