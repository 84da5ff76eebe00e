"""Nominal controllers: what the safety filter minimally modifies."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import NDArray

from ..dynamics import Dynamics
from .reference import Reference, ReferenceSample


class NominalController(ABC):
    """A (possibly unsafe) controller ``u_nom = kappa_nom(x, t)``.

    ``theta`` is the parameter vector it uses: the current estimate by default, or
    the truth for the paper's variant whose nominal knows it (the filter never does).
    """

    def prepare(self, times: NDArray[np.float64]) -> None:
        """Called once before a run with the time of every step (default: nothing to do)."""

    @abstractmethod
    def compute(
        self,
        dynamics: Dynamics,
        t: float,
        q: NDArray[np.float64],
        v: NDArray[np.float64],
        theta: NDArray[np.float64],
        k: int | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(u_nom, position_reference)`` at the state last given to ``dynamics.update``.

        ``k`` is the step index of ``t`` in the times given to :meth:`prepare`, if any.
        """


class ReferenceTracking(NominalController):
    """A controller that tracks a time-only reference, tabulated once per run.

    Args:
        reference: The desired trajectory.
    """

    def __init__(self, reference: Reference) -> None:
        self.reference = reference
        self._table: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]] | None = None

    def prepare(self, times: NDArray[np.float64]) -> None:
        self._table = self.reference.sample_many(times)

    def sample(self, t: float, k: int | None) -> ReferenceSample:
        """The reference at step ``k`` from the table, or evaluated at ``t``."""
        if k is not None and self._table is not None:
            p, v, a = self._table
            return ReferenceSample(p[k], v[k], a[k])
        return self.reference(t)
