"""Simulated plants (the truth the controller acts on)."""

from .mujoco_plant import MujocoPlant
from .plant import Plant

__all__ = ["MujocoPlant", "Plant"]
