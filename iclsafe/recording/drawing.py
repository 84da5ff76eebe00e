"""How a scenario is drawn in its recording: the planar arena, the reference path, the drawing plane."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray


@dataclass
class Drawing:
    """How to draw a scenario in the recording's 2-D view.

    Attributes:
        lower, upper: Corners of the arena in the planar coordinates, shape ``(2,)``.
        points_slice: Which entries of ``Trace.points`` are the planar position.
        reference_path: Positions of the reference over the run, shape ``(n, 2)``.
        axis_names: Labels of the two planar axes.
        plane: The world axes the planar coordinates lie in (``"xy"`` or ``"xz"``), for the 3-D view.
        surface_depth: Half-depth [m] of the barrier surfaces drawn out of the plane (0: outlines only).
    """

    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    points_slice: slice = field(default_factory=lambda: slice(0, 2))
    reference_path: NDArray[np.float64] | None = None
    axis_names: tuple[str, str] = ("x", "y")
    plane: str = "xy"
    surface_depth: float = 0.0

    def embed(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Planar points ``(n, 2)`` as world points ``(n, 3)`` in :attr:`plane`."""
        out = np.zeros((len(points), 3))
        out[:, ["xyz".index(a) for a in self.plane]] = points[:, :2]
        return out
