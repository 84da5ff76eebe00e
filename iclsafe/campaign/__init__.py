"""Safety campaigns: many randomized episodes of a scenario, on this machine or a Ray cluster, replayable by seed.

Episode ``i`` of a campaign with root seed ``S`` and ``N`` episodes draws everything random
(true parameters, initial estimate, start, reference, optionally the gain) from
``numpy.random.SeedSequence(S).spawn(N)[i]``, so a row depends only on ``(S, i, mode)`` and the
settings, never on the workers or the order. See ``iclsafe campaign --help`` and the README.

Layering: this package uses :mod:`iclsafe.scenarios`; the scenarios never import it. The names
below are loaded on first use: the campaign driver (settings, store, engines, report) never
loads the simulation stack, which only the workers (and the scenario's randomizer) need.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._lazy import lazy_exports

_WHERE = {
    "BUILT_IN": "registry", "resolve": "registry",
    "CampaignOutcome": "runner", "CampaignStop": "runner", "run_campaign": "runner", "stop_on_signals": "runner",
    "CampaignReport": "report", "ModeStats": "report", "summarize": "report", "write_plots": "report",
    "CampaignSettings": "settings",
    "Engine": "engine",
    "EpisodeRow": "row",
    "EpisodeSpec": "..episode",
    "Gen3Randomizer": "..scenarios.gen3",
    "LightArmRandomizer": "..scenarios.light_arm",
    "LocalEngine": "local_engine",
    "PandaRandomizer": "..scenarios.panda",
    "PaperExampleRandomizer": "..scenarios.paper_example",
    "PayloadRandomizer": "..scenarios.payload",
    "PointMassRandomizer": "..scenarios.point_mass",
    "RayEngine": "ray_engine",
    "ResultStore": "store", "read_results": "store", "read_table": "store",
    "ScenarioRandomizer": "..scenarios.randomizer", "barrier_values": "..scenarios.randomizer",
    "TwoLinkArmRandomizer": "..scenarios.two_link_arm",
    "UnitStates": "units",
    "draw_episode": "worker", "run_unit": "worker", "run_units": "worker",
}

__all__ = [
    "BUILT_IN",
    "CampaignOutcome",
    "CampaignReport",
    "CampaignSettings",
    "CampaignStop",
    "Engine",
    "EpisodeRow",
    "EpisodeSpec",
    "Gen3Randomizer",
    "LightArmRandomizer",
    "LocalEngine",
    "PandaRandomizer",
    "ModeStats",
    "PaperExampleRandomizer",
    "PayloadRandomizer",
    "PointMassRandomizer",
    "RayEngine",
    "ResultStore",
    "ScenarioRandomizer",
    "TwoLinkArmRandomizer",
    "UnitStates",
    "barrier_values",
    "draw_episode",
    "read_results",
    "read_table",
    "resolve",
    "run_campaign",
    "run_unit",
    "run_units",
    "stop_on_signals",
    "summarize",
    "write_plots",
]


__getattr__, __dir__ = lazy_exports(__name__, _WHERE)


if TYPE_CHECKING:
    from .engine import Engine
    from ..episode import EpisodeSpec
    from ..scenarios.gen3 import Gen3Randomizer
    from ..scenarios.light_arm import LightArmRandomizer
    from .local_engine import LocalEngine
    from ..scenarios.panda import PandaRandomizer
    from ..scenarios.paper_example import PaperExampleRandomizer
    from ..scenarios.payload import PayloadRandomizer
    from ..scenarios.point_mass import PointMassRandomizer
    from ..scenarios.randomizer import ScenarioRandomizer, barrier_values
    from .ray_engine import RayEngine
    from .registry import BUILT_IN, resolve
    from .report import CampaignReport, ModeStats, summarize, write_plots
    from .row import EpisodeRow
    from .runner import CampaignOutcome, CampaignStop, run_campaign, stop_on_signals
    from .settings import CampaignSettings
    from .store import ResultStore, read_results, read_table
    from ..scenarios.two_link_arm import TwoLinkArmRandomizer
    from .units import UnitStates
    from .worker import draw_episode, run_unit, run_units
