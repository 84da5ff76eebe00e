"""Safety campaigns: many randomized episodes of a scenario, on this machine or a Ray cluster, replayable by seed.

Episode ``i`` of a campaign with root seed ``S`` and ``N`` episodes draws everything random
(true parameters, initial estimate, start, reference, optionally the gain) from
``numpy.random.SeedSequence(S).spawn(N)[i]``, so a row depends only on ``(S, i, mode)`` and the
settings, never on the workers or the order. See ``iclsafe campaign --help`` and the README.

Layering: this package uses :mod:`iclsafe.scenarios`; the scenarios never import it.
"""

from .engine import Engine
from .episode import EpisodeSpec
from .light_arm_randomizer import LightArmRandomizer
from .local_engine import LocalEngine
from .panda_randomizer import PandaRandomizer
from .paper_example_randomizer import PaperExampleRandomizer
from .point_mass_randomizer import PointMassRandomizer
from .randomizer import ScenarioRandomizer, barrier_values
from .ray_engine import RayEngine
from .registry import BUILT_IN, resolve
from .report import CampaignReport, ModeStats, summarize, write_plots
from .row import EpisodeRow
from .runner import CampaignOutcome, run_campaign
from .settings import CampaignSettings
from .store import ResultStore, read_results
from .two_link_arm_randomizer import TwoLinkArmRandomizer
from .worker import draw_episode, run_unit, run_units

__all__ = [
    "BUILT_IN",
    "CampaignOutcome",
    "CampaignReport",
    "CampaignSettings",
    "Engine",
    "EpisodeRow",
    "EpisodeSpec",
    "LightArmRandomizer",
    "LocalEngine",
    "ModeStats",
    "PandaRandomizer",
    "PaperExampleRandomizer",
    "PointMassRandomizer",
    "RayEngine",
    "ResultStore",
    "ScenarioRandomizer",
    "TwoLinkArmRandomizer",
    "barrier_values",
    "draw_episode",
    "read_results",
    "resolve",
    "run_campaign",
    "run_units",
    "run_unit",
    "summarize",
    "write_plots",
]
