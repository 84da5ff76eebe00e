"""Campaign episodes of the 7-joint arm."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .settings import DEFAULT_SOLVER
from .. import mjcf
from ..parameters import Box, ParameterSet
from ..scenarios import PANDA_MODEL, PandaConfig, Scenario, panda
from .episode import EpisodeSpec
from .mujoco_truth import joint_box, model_with_truth
from .randomizer import ScenarioRandomizer


class PandaRandomizer(ScenarioRandomizer):
    """The 7-joint arm: truth (mass, three dampings) and estimate in the config's box, a start within
    :attr:`start_width` of the home pose in every joint (and 0.01 inside every barrier), the sinusoids'
    common phase and amplitude (x0.8 .. x1.2), optionally the scale-free gain ``icl_rate``."""

    name = "panda"
    scenario = staticmethod(panda)
    """The scenario an episode is built with (a subclass for another arm of the Panda's form gives its own)."""
    margin = 0.01  # [m] and [rad]
    start_width = 0.5
    """[rad] Starts are drawn within this of ``config.initial_q`` in each joint (the home pose, above the
    table and clear of the sphere); the reference then sweeps every joint past its limits."""

    def __init__(self, config: PandaConfig = PandaConfig(), model: str | Path = PANDA_MODEL) -> None:
        self.config = config
        self.model = model
        self._box = joint_box(mjcf.load_model(model))

    def parameter_set(self) -> ParameterSet:
        return Box(self.config.theta_lower, self.config.theta_upper)

    def configuration_box(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        q = np.asarray(self.config.initial_q, dtype=float)
        return np.maximum(q - self.start_width, self._box[0]), np.minimum(q + self.start_width, self._box[1])

    def build(self, episode: EpisodeSpec, mode: str, solver: str = DEFAULT_SOLVER) -> Scenario:
        cfg = self.config
        gains: dict[str, Any] = (
            {"icl_rate": cfg.icl_rate * episode.icl_gain_factor} if cfg.icl_rate is not None
            else {"icl_gain": cfg.icl_gain * episode.icl_gain_factor}
        )
        config = replace(
            cfg,
            theta_hat_0=tuple(episode.theta_hat_0),
            reference_amplitude=tuple(episode.reference_scale * np.asarray(cfg.reference_amplitude)),
            reference_phase=episode.reference_phase,
            initial_q=cfg.initial_q if episode.q0 is None else tuple(episode.q0),
            **gains,
        )
        model = model_with_truth(self.model, cfg.uncertain_joints, episode.theta_true)
        return self.scenario(model, mode=mode, config=config, solver=solver)
