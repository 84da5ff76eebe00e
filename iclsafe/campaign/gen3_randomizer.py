"""Campaign episodes of the 7-joint arm with no armature."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from .settings import DEFAULT_SOLVER
from .. import mjcf
from ..parameters import Box, ParameterSet
from ..scenarios import GEN3_MODEL, Gen3Config, Scenario, gen3
from .episode import EpisodeSpec
from .mujoco_truth import model_with_truth
from .randomizer import ScenarioRandomizer


def _limited_box(model: mujoco.MjModel) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Each joint's range where it has one, ``(-inf, inf)`` where it is continuous, shape ``(nq,)`` each."""
    limited = model.jnt_limited.astype(bool)
    lo = np.where(limited, model.jnt_range[:, 0], -np.inf).astype(float)
    hi = np.where(limited, model.jnt_range[:, 1], np.inf).astype(float)
    return lo, hi


class Gen3Randomizer(ScenarioRandomizer):
    """The 7-joint arm with no armature: truth (mass, three dampings) and estimate in the config's box, a
    start within :attr:`start_width` of ``config.initial_q`` in every joint (inside the limited joints'
    ranges, and 0.01 inside every barrier), the sinusoids' common phase and amplitude (x0.8 .. x1.2),
    optionally the scale-free gain ``icl_rate``."""

    name = "gen3"
    margin = 0.01  # [m] and [rad]
    start_width = 0.5
    """[rad] Starts are drawn within this of ``config.initial_q`` in each joint (above the table and clear of
    the sphere); the reference then sweeps joints 4 and 6 past their limits."""

    def __init__(self, config: Gen3Config = Gen3Config(), model: str | Path = GEN3_MODEL) -> None:
        self.config = config
        self.model = model
        self._box = _limited_box(mjcf.load_model(model))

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
        return gen3(model, mode=mode, config=config, solver=solver)
