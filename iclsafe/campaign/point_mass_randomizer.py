"""Campaign episodes of the point mass."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .settings import DEFAULT_SOLVER
from ..parameters import Box, ParameterSet
from ..scenarios import POINT_MASS_MODEL, PointMassConfig, Scenario, point_mass
from .episode import EpisodeSpec
from .mujoco_truth import model_with_truth
from .randomizer import ScenarioRandomizer, episode_overrides


class PointMassRandomizer(ScenarioRandomizer):
    """The point mass: truth (mass, two dampings) and estimate in the config's box, a start anywhere in the
    arena ``[-c, c]^2`` 2 cm inside every barrier, the ellipse's phase and radii (x0.8 .. x1.2), optionally ``k_CL``."""

    name = "point_mass"
    margin = 0.02  # [m] (the barriers are normalised: h is a distance)

    def __init__(self, config: PointMassConfig = PointMassConfig(), model: str | Path = POINT_MASS_MODEL) -> None:
        self.config = config
        self.model = model

    def parameter_set(self) -> ParameterSet:
        return Box(self.config.theta_lower, self.config.theta_upper)

    def configuration_box(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        c = self.config.shape_c
        return np.array([-c, -c]), np.array([c, c])

    def build(self, episode: EpisodeSpec, mode: str, solver: str = DEFAULT_SOLVER) -> Scenario:
        cfg = self.config
        config = replace(cfg, **episode_overrides(cfg, episode))
        model = model_with_truth(self.model, cfg.uncertain_joints, episode.theta_true)
        return point_mass(model, mode=mode, config=config, solver=solver)
