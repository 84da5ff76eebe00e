"""Nominal controllers: what the safety filter minimally modifies."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import NDArray

from ..dynamics import Dynamics


class NominalController(ABC):
    """A (possibly unsafe) controller ``u_nom = kappa_nom(x, t)``.

    ``theta`` is the parameter vector it uses: the current estimate by default, or
    the truth for the paper's variant whose nominal knows it (the filter never does).
    """

    @abstractmethod
    def compute(
        self,
        dynamics: Dynamics,
        t: float,
        q: NDArray[np.float64],
        v: NDArray[np.float64],
        theta: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(u_nom, position_reference)`` at the state last given to ``dynamics.update``."""
