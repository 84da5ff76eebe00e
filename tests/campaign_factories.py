"""Scenarios for ``iclsafe campaign module:factory`` in the tests (importable by the spawned workers)."""

from __future__ import annotations

from iclsafe.campaign import EpisodeSpec, PointMassRandomizer, ScenarioRandomizer
from iclsafe.scenarios import Scenario


class FailingOnEpisodeOne(PointMassRandomizer):
    """The point mass, except that building episode 1 in a mode other than robust raises (a bug in a user's
    scenario; the robust build of the start check, while the episode is drawn, still works)."""

    name = "failing_point_mass"

    def build(self, episode: EpisodeSpec, mode: str, solver: str = "piqp") -> Scenario:
        if episode.episode == 1 and episode.q0 is not None and mode != "robust":
            raise RuntimeError("boom in episode one")
        return super().build(episode, mode, solver)


def failing_point_mass() -> ScenarioRandomizer:
    return FailingOnEpisodeOne()


def not_a_randomizer() -> object:
    return 42
