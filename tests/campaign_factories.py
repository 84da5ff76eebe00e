"""Scenarios for ``iclsafe campaign module:factory`` in the tests (importable by the spawned workers)."""

from __future__ import annotations

import multiprocessing
import os
import signal

from iclsafe.filter import DEFAULT_SOLVER
from iclsafe.campaign import EpisodeSpec, PointMassRandomizer, ScenarioRandomizer
from iclsafe.scenarios import Scenario


class FailingOnEpisodeOne(PointMassRandomizer):
    """The point mass, except that building episode 1 in a mode other than robust raises (a bug in a user's
    scenario; the robust build of the start check, while the episode is drawn, still works)."""

    name = "failing_point_mass"

    def build(self, episode: EpisodeSpec, mode: str, solver: str = DEFAULT_SOLVER) -> Scenario:
        if episode.episode == 1 and episode.q0 is not None and mode != "robust":
            raise RuntimeError("boom in episode one")
        return super().build(episode, mode, solver)


def failing_point_mass() -> ScenarioRandomizer:
    return FailingOnEpisodeOne()


def not_a_randomizer() -> object:
    return 42


class CrashingOnEpisodeOne(PointMassRandomizer):
    """The point mass, except that running episode 1 in mode icl kills its process (a segfault in a native library)."""

    name = "crashing_point_mass"

    def build(self, episode: EpisodeSpec, mode: str, solver: str = DEFAULT_SOLVER) -> Scenario:
        if episode.episode == 1 and mode == "icl" and episode.q0 is not None:
            os.kill(os.getpid(), signal.SIGSEGV)
        return super().build(episode, mode, solver)


def crashing_point_mass() -> ScenarioRandomizer:
    return CrashingOnEpisodeOne()


UNIT_LOG = "ICLSAFE_TEST_UNIT_LOG"
"""Environment variable: a file where :class:`LoggedPointMass` appends ``pid episode mode`` as each unit starts."""


class LoggedPointMass(PointMassRandomizer):
    """The point mass, noting which process starts which unit (so a test can kill the worker of a given unit)."""

    name = "logged_point_mass"

    def build(self, episode: EpisodeSpec, mode: str, solver: str = DEFAULT_SOLVER) -> Scenario:
        scenario = super().build(episode, mode, solver)
        log = os.environ.get(UNIT_LOG)
        checking = multiprocessing.current_process().name == "iclsafe-check"  # the campaign's scenario check, not a unit
        if log and episode.q0 is not None and not checking:
            with open(log, "a") as f:
                f.write(f"{os.getpid()} {episode.episode} {mode}\n")
        return scenario


def logged_point_mass() -> ScenarioRandomizer:
    return LoggedPointMass()


def never_returns() -> ScenarioRandomizer:
    """A factory that hangs (the scenario check's time limit ends it)."""
    import time

    time.sleep(3600)
    raise AssertionError("unreachable")


def out_of_memory() -> ScenarioRandomizer:
    """A factory that meets MuJoCo's allocation failure, as under a memory cap (ulimit -v)."""
    import mujoco

    raise mujoco.FatalError("Could not allocate memory")
