"""Ready-made scenarios (each builds a ClosedLoop from a model and a config)."""

from .mujoco_scenario import EstimatorSettings, mujoco_scenario
from .paper_example import PAPER_MODEL, PaperExampleConfig, paper_example, paper_regressor
from .point_mass import DEFAULT_MODEL as POINT_MASS_MODEL
from .point_mass import PointMassConfig, point_mass
from .scenario import Drawing, RunResult, Scenario
from .two_link_arm import DEFAULT_MODEL as TWO_LINK_ARM_MODEL
from .two_link_arm import TwoLinkArmConfig, two_link_arm

__all__ = [
    "TWO_LINK_ARM_MODEL",
    "TwoLinkArmConfig",
    "two_link_arm",
    "EstimatorSettings",
    "mujoco_scenario",
    "PAPER_MODEL",
    "PaperExampleConfig",
    "paper_example",
    "paper_regressor",
    "Drawing",
    "POINT_MASS_MODEL", "PointMassConfig", "RunResult", "Scenario", "point_mass"]
