"""What defines a campaign: the scenario, the number of episodes, the root seed, the modes, the duration."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .. import __version__
from ..exceptions import ConfigurationError

FORMAT = 2
"""Version of the results file's layout (bumped when the columns change; 2: the first h > 0, infeasible and fault
steps, the stop step and the barrier rows involved)."""

IDENTITY_FIELDS = ("scenario", "episodes", "seed", "modes", "duration", "randomize_gain", "solver", "format")
"""The metadata that must be equal for ``--resume`` to continue a results file (the iclsafe version is stored, not compared)."""

MAX_SEED = 2**63 - 1

MODES = ("icl", "robust", "oracle")
"""The filter modes (``iclsafe.filter.Mode``'s values; not imported here, so the campaign driver stays light)."""

DEFAULT_SOLVER = "projection"
"""``iclsafe.filter.DEFAULT_SOLVER`` (repeated, not imported, for the same reason; a test checks they agree)."""


@dataclass(frozen=True)
class CampaignSettings:
    """One campaign.

    Attributes:
        scenario: A ready-made name (:data:`iclsafe.ready_made.NAMES`) or ``module:factory``
            (a callable returning a :class:`~iclsafe.campaign.ScenarioRandomizer`).
        episodes: ``N`` > 0; episode ``i`` (``0 <= i < N``) draws from ``SeedSequence(seed).spawn(N)[i]``.
        seed: Root entropy ``S`` (``0 <= S < 2**63``).
        modes: The filter modes each episode runs in (``icl``, ``robust``, ``oracle``), no repeats.
        duration: Simulated seconds per run (a whole number of physics steps).
        randomize_gain: Also draw the ICL gain (a log-uniform factor on the scenario's).
        solver: The QP solver every run uses.
    """

    scenario: str
    episodes: int
    seed: int = 0
    modes: tuple[str, ...] = ("icl", "robust", "oracle")
    duration: float = 30.0
    randomize_gain: bool = False
    solver: str = DEFAULT_SOLVER
    format: int = field(default=FORMAT)

    def __post_init__(self) -> None:
        if isinstance(self.episodes, bool) or not isinstance(self.episodes, (int, np.integer)) or self.episodes <= 0:
            raise ConfigurationError(f"--episodes must be a positive whole number, got {self.episodes!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or not 0 <= self.seed <= MAX_SEED:
            raise ConfigurationError(f"--seed must be a whole number in [0, 2**63), got {self.seed!r}")
        valid = list(MODES)
        if not self.modes:
            raise ConfigurationError(f"--modes needs at least one mode; valid: {' '.join(valid)}")
        for mode in self.modes:
            if mode not in valid:
                raise ConfigurationError(f"unknown mode {mode!r} in --modes; valid: {' '.join(valid)}")
        if len(set(self.modes)) != len(self.modes):
            raise ConfigurationError(f"--modes repeats a mode: {' '.join(self.modes)}")
        if not (isinstance(self.duration, (int, float)) and math.isfinite(self.duration) and self.duration > 0):
            raise ConfigurationError(f"--duration must be positive and finite [s], got {self.duration!r}")
        object.__setattr__(self, "episodes", int(self.episodes))
        object.__setattr__(self, "seed", int(self.seed))
        object.__setattr__(self, "modes", tuple(self.modes))
        object.__setattr__(self, "duration", float(self.duration))

    def episode_seed(self, episode: int) -> np.random.SeedSequence:
        """``SeedSequence(seed).spawn(episodes)[episode]`` (the episode's own stream, whatever the workers or the order), built directly from its spawn key."""
        if not 0 <= episode < self.episodes:
            raise ConfigurationError(f"episode {episode} is outside this campaign's 0..{self.episodes - 1}")
        return np.random.SeedSequence(self.seed, spawn_key=(int(episode),))

    def metadata(self) -> dict[str, Any]:
        """What the results file stores about the campaign (its schema metadata)."""
        out = asdict(self)
        out["modes"] = list(self.modes)
        out["version"] = __version__
        return out

    @classmethod
    def from_metadata(cls, data: dict[str, Any]) -> "CampaignSettings":
        """The settings stored in a results file (inverse of :meth:`metadata`)."""
        try:
            return cls(
                scenario=str(data["scenario"]), episodes=int(data["episodes"]), seed=int(data["seed"]),
                modes=tuple(data["modes"]), duration=float(data["duration"]), randomize_gain=bool(data["randomize_gain"]),
                solver=str(data["solver"]), format=int(data["format"]),
            )
        except (KeyError, TypeError, ValueError) as err:
            raise ConfigurationError(f"the results file's campaign metadata is incomplete or invalid ({err})") from None

    def differences(self, other: "CampaignSettings") -> list[str]:
        """The identity fields where ``other`` differs, as ``"name: this vs other"``."""
        mine, theirs = self.metadata(), other.metadata()
        return [f"{k} {theirs[k]!r} (this campaign: {mine[k]!r})" for k in IDENTITY_FIELDS if mine[k] != theirs[k]]
