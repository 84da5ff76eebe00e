"""Ready-made scenarios (each builds a ClosedLoop from a model and a config)."""

from .assembly import EstimatorSettings, FilterSettings, closed_loop
from .check import CheckReport, Fix, RowShortfall, Trial, check_scenario
from .mujoco_scenario import ModelSpec, mujoco_scenario
from .gen3 import DEFAULT_MODEL as GEN3_MODEL
from .gen3 import Gen3Config, gen3
from .light_arm import DEFAULT_MODEL as LIGHT_ARM_MODEL
from .light_arm import LightArmConfig, light_arm
from .panda import DEFAULT_MODEL as PANDA_MODEL
from .panda import PandaConfig, panda
from .payload import PayloadConfig, moments_for, payload, payload_change, payload_parameters
from .paper_example import PAPER_MODEL, PaperExampleConfig, paper_example, paper_regressor
from .point_mass import DEFAULT_MODEL as POINT_MASS_MODEL
from .point_mass import PointMassConfig, point_mass
from .scenario import Drawing, RunResult, Scenario, ScenarioSession
from .two_link_arm import DEFAULT_MODEL as TWO_LINK_ARM_MODEL
from .two_link_arm import TwoLinkArmConfig, two_link_arm

__all__ = [
    "CheckReport",
    "Drawing",
    "EstimatorSettings",
    "FilterSettings",
    "Fix",
    "GEN3_MODEL",
    "Gen3Config",
    "LIGHT_ARM_MODEL",
    "LightArmConfig",
    "ModelSpec",
    "PANDA_MODEL",
    "PAPER_MODEL",
    "PandaConfig",
    "POINT_MASS_MODEL",
    "PaperExampleConfig",
    "PayloadConfig",
    "PointMassConfig",
    "RowShortfall",
    "RunResult",
    "Scenario",
    "ScenarioSession",
    "TWO_LINK_ARM_MODEL",
    "Trial",
    "TwoLinkArmConfig",
    "check_scenario",
    "closed_loop",
    "gen3",
    "light_arm",
    "moments_for",
    "mujoco_scenario",
    "panda",
    "paper_example",
    "paper_regressor",
    "payload",
    "payload_change",
    "payload_parameters",
    "point_mass",
    "two_link_arm",
]
