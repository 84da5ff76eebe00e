"""Campaign episodes of the 7-joint arm carrying an unknown payload."""

from __future__ import annotations

import copy
import itertools
from dataclasses import replace
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .. import mjcf
from ..dynamics import body_parameters, payload_box
from ..parameters import Box, ParameterSet
from ..exceptions import ConfigurationError
from ..scenarios import PANDA_MODEL, PayloadConfig, Scenario, moments_for, payload, payload_parameters
from .episode import EpisodeSpec
from .panda_randomizer import PandaRandomizer
from .settings import DEFAULT_SOLVER


class PayloadRandomizer(PandaRandomizer):
    """The payload scenario: a physically consistent truth (a payload of mass ``m`` in the config's range, its centre
    of mass ``c`` in the config's box, its moments ``m`` times the config's per kilogram, and the three dampings in
    ``[0, damping_upper]``), the corners of that seven-number box first (mass, centre, dampings: 128 of them), then
    uniform draws; the estimate uniform in Theta (the ten-parameter box, where it need not be consistent); the start
    and the reference as for the 7-joint arm."""

    name = "payload"
    check_duration = 0.5
    """[s] The robust start check is shorter than the arm's 1 s: before the filter's cutting planes (step 4), over the
    whole ten-parameter box the robust rows of the default start found no input on 9 steps after 0.98 s, while icl's
    data have narrowed the mass to a third of its range by 0.6 s. ``iclsafe check payload`` now passes the whole 1 s;
    0.5 s is kept so that a seed draws the episodes the README's campaign measured."""

    def __init__(self, config: PayloadConfig = PayloadConfig(), model: str | Path = PANDA_MODEL) -> None:
        super().__init__(config, model)
        self.config: PayloadConfig = config
        heaviest = moments_for(config, config.payload_mass_range[1])
        if not all(0.0 <= x <= config.payload_max_moment for x in heaviest):
            raise ConfigurationError(
                f"the heaviest payload's moments {heaviest} (the config's per kilogram) exceed payload_max_moment="
                f"{config.payload_max_moment} kg m^2: the truth would leave Theta"
            )
        self._arm = mjcf.load_model(model)
        self._own = body_parameters(self._arm, config.body)
        k = len(config.uncertain_joints)
        lower, upper = payload_box(
            self._arm, config.body, config.payload_mass_range, config.payload_com_lower, config.payload_com_upper,
            max_moment=config.payload_max_moment,
        )
        self._theta = Box(np.concatenate([lower, np.zeros(k)]), np.concatenate([upper, np.full(k, config.damping_upper)]))
        self._physical = (
            np.array([config.payload_mass_range[0], *config.payload_com_lower, *np.zeros(k)]),
            np.array([config.payload_mass_range[1], *config.payload_com_upper, *np.full(k, config.damping_upper)]),
        )

    def parameter_set(self) -> ParameterSet:
        return self._theta

    def _theta_of(self, physical: NDArray[np.float64]) -> NDArray[np.float64]:
        """``theta`` of ``[m, cx, cy, cz, d...]``: the body with that payload, then the dampings."""
        m, com = float(physical[0]), physical[1:4]
        pi = self._own + payload_parameters(m, (float(com[0]), float(com[1]), float(com[2])), moments_for(self.config, m))
        return np.concatenate([pi, physical[4:]])

    def corners(self) -> list[NDArray[np.float64]]:
        lo, hi = self._physical
        return [self._theta_of(np.where(np.array(bits[::-1], dtype=bool), hi, lo)) for bits in itertools.product((0, 1), repeat=lo.size)]

    def sample_theta(self, rng: np.random.Generator) -> NDArray[np.float64]:
        return self._theta_of(rng.uniform(*self._physical))

    def sample_theta_hat_0(self, rng: np.random.Generator, theta_true: NDArray[np.float64]) -> NDArray[np.float64]:
        return rng.uniform(self._theta.lower, self._theta.upper)

    def build(self, episode: EpisodeSpec, mode: str, solver: str = DEFAULT_SOLVER) -> Scenario:
        cfg = self.config
        theta = np.asarray(episode.theta_true, dtype=float)
        m = float(np.clip(theta[0] - self._own[0], *cfg.payload_mass_range))  # (a corner comes back off by round-off)
        com = (theta[1:4] - self._own[1:4]) / m if m > 0.0 else np.asarray(cfg.com, dtype=float)
        com = np.clip(com, cfg.payload_com_lower, cfg.payload_com_upper)
        rate = None if cfg.icl_rate is None else cfg.icl_rate * episode.icl_gain_factor
        gain = cfg.icl_gain if cfg.icl_rate is not None else cfg.icl_gain * episode.icl_gain_factor
        c = (float(x) for x in com)
        config = replace(
            cfg,
            mass=m, com=(next(c), next(c), next(c)), moments=moments_for(cfg, m),
            theta_hat_0=tuple(episode.theta_hat_0),
            reference_amplitude=tuple(episode.reference_scale * np.asarray(cfg.reference_amplitude)),
            reference_phase=episode.reference_phase,
            initial_q=cfg.initial_q if episode.q0 is None else tuple(episode.q0),
            icl_rate=rate, icl_gain=gain,
        )
        model = copy.deepcopy(self._arm)
        model.dof_damping[mjcf.uncertain_dofs(model, cfg.uncertain_joints)] = theta[10:]
        return payload(model, mode=mode, config=config, solver=solver)
