"""What a planar barrier's zero level looks like, for drawing: straight pieces and circles.

A barrier says what its boundary is (:meth:`~iclsafe.barriers.Barrier.surfaces`); the recorder
turns these few primitives into 3-D shapes extruded out of the drawing plane. A new barrier
type draws itself by returning them, without a change to the recorder.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class Segment:
    """A straight piece of the zero level from ``start`` to ``end`` (planar coordinates, shape ``(2,)``)."""

    start: NDArray[np.float64]
    end: NDArray[np.float64]


@dataclass(frozen=True)
class Circle:
    """A circular zero level: ``center`` (shape ``(2,)``) and ``radius`` [units of the coordinates]."""

    center: NDArray[np.float64]
    radius: float


Surface = Segment | Circle
