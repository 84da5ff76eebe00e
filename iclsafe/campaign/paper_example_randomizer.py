"""Campaign episodes of the paper's Section VI example."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from .settings import DEFAULT_SOLVER
from ..exceptions import ConfigurationError
from ..parameters import Ball, ParameterSet
from ..scenarios import PaperExampleConfig, Scenario, paper_example
from .episode import EpisodeSpec
from .randomizer import ScenarioRandomizer, episode_overrides


class PaperExampleRandomizer(ScenarioRandomizer):
    """The paper example: the truth uniform in the paper's ball ``||theta|| <= 43``; ``theta_hat_0`` uniform in
    that ball within ``vartheta_bar = 22`` of the truth (Assumption 1: the initial error is at most
    ``vartheta_bar``); a start in ``[-c, c]^2`` with every ``B_i < -0.05``; the spiral's phase and radii
    (x0.8 .. x1.2); optionally ``k_CL``. The nominal controller knows ``theta``, as in the paper."""

    name = "paper_example"
    margin = 0.05  # [-] (the paper's raw barrier values)

    def __init__(self, config: PaperExampleConfig = PaperExampleConfig()) -> None:
        self.config = config

    def parameter_set(self) -> ParameterSet:
        return Ball(self.config.theta_bar, dim=4)

    def configuration_box(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        c = self.config.c
        return np.array([-c, -c]), np.array([c, c])

    def sample_theta_hat_0(self, rng: np.random.Generator, theta_true: NDArray[np.float64]) -> NDArray[np.float64]:
        """Uniform in ``Theta`` intersected with the ball of radius ``vartheta_bar`` around the truth (by rejection)."""
        theta = self.parameter_set()
        radius = self.config.vartheta_bar
        for _ in range(self.max_tries):
            direction = rng.standard_normal(theta_true.size)
            direction /= np.linalg.norm(direction)
            candidate = theta_true + radius * rng.uniform() ** (1.0 / theta_true.size) * direction
            if theta.contains(candidate):
                return candidate
        raise ConfigurationError(f"no theta_hat_0 in Theta within {radius:g} of {theta_true.tolist()} in {self.max_tries} draws")

    def build(self, episode: EpisodeSpec, mode: str, solver: str = DEFAULT_SOLVER) -> Scenario:
        cfg = self.config
        config = replace(cfg, **{**episode_overrides(cfg, episode), "theta_true": tuple(episode.theta_true)})
        return paper_example(mode, config, solver=solver)
