"""Ready-made scenarios (each builds a ClosedLoop from a model and a config)."""

from .point_mass import DEFAULT_MODEL as POINT_MASS_MODEL
from .point_mass import PointMassConfig, point_mass
from .scenario import Drawing, RunResult, Scenario

__all__ = ["Drawing", "POINT_MASS_MODEL", "PointMassConfig", "RunResult", "Scenario", "point_mass"]
