"""Campaign episodes of the light three-link arm at 20 ms."""

from __future__ import annotations

from dataclasses import replace
from typing import Any
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .settings import DEFAULT_SOLVER
from .. import mjcf
from ..parameters import Box, ParameterSet
from ..scenarios import LIGHT_ARM_MODEL, LightArmConfig, Scenario, light_arm
from .episode import EpisodeSpec
from .mujoco_truth import joint_box, model_with_truth
from .randomizer import ScenarioRandomizer


class LightArmRandomizer(ScenarioRandomizer):
    """The light arm: truth (mass, shoulder and elbow dampings) and estimate in the config's box, a start within
    :attr:`start_width` of the designed start in every joint and 0.01 inside every barrier, the sinusoids' common phase and amplitude (x0.8 .. x1.2), optionally
    the gain (the scale-free ``icl_rate`` when the config uses it, else ``k_CL``)."""

    name = "light_arm"
    margin = 0.01  # [m] and [rad]
    start_width = 0.25
    """[rad] Starts are drawn within this of ``config.initial_q`` in each joint, not in the whole ranges: at this
    inertia and step the motors cannot meet the robust rows (which icl uses until it has learned) from most of
    the joint space, so from far away both stop infeasible at once (measured: every one of a few such starts)."""

    def __init__(self, config: LightArmConfig = LightArmConfig(), model: str | Path = LIGHT_ARM_MODEL) -> None:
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
        overrides: dict[str, Any] = dict(
            theta_hat_0=tuple(episode.theta_hat_0),
            reference_amplitude=tuple(episode.reference_scale * np.asarray(cfg.reference_amplitude)),
            reference_phase=episode.reference_phase,
            initial_q=cfg.initial_q if episode.q0 is None else tuple(episode.q0),
            **gains,
        )
        config = replace(cfg, **overrides)
        model = model_with_truth(self.model, cfg.uncertain_joints, episode.theta_true)
        return light_arm(model, mode=mode, config=config, solver=solver)
