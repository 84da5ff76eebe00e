"""Ready-made scenarios (each builds a ClosedLoop from a model and a config)."""

from .paper_example import PAPER_MODEL, PaperExampleConfig, paper_example, paper_regressor
from .point_mass import DEFAULT_MODEL as POINT_MASS_MODEL
from .point_mass import PointMassConfig, point_mass
from .scenario import Drawing, RunResult, Scenario

__all__ = [
    "PAPER_MODEL",
    "PaperExampleConfig",
    "paper_example",
    "paper_regressor",
    "Drawing",
    "POINT_MASS_MODEL", "PointMassConfig", "RunResult", "Scenario", "point_mass"]
