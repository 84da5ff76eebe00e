"""Simulated plants (the truth the controller acts on)."""

from .euler_plant import EulerPlant
from .mujoco_plant import MujocoPlant
from .plant import Plant

__all__ = ["EulerPlant", "MujocoPlant", "Plant"]
