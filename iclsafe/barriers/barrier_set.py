"""A vector barrier candidate ``B = (h_1, ..., h_d)`` on one coordinate map."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from ..exceptions import ConfigurationError
from .barrier import Barrier
from .class_k import ClassK, Linear
from .coordinates import Coordinates


@dataclass(frozen=True)
class BarrierSet:
    r"""Several barriers written in the same coordinates, with one ``gamma`` and lifting gain.

    The safe set is the intersection :math:`\{y : h_i(y) \le 0\ \forall i\}` (eq. 3):
    one constraint row per barrier, all enforced together.

    Args:
        barriers: The ``h_i``; all of dimension ``coordinates.dim``.
        coordinates: The map ``q -> y`` for a MuJoCo model; ``None`` for the paper
            form, where ``y`` is the state ``x`` itself.
        gamma: Extended class-K function of the row condition.
        lift_gain: ``lambda > 0`` of the relative-degree-2 lifting
            ``psi = hdot + lambda h`` [1/s]; unused for the paper form.
        margin: ``delta >= 0`` [units of ``h``], default 0: the rows keep ``h_i + delta <= 0``,
            while summaries and recordings report ``h_i`` itself. Not needed for safety (the
            rows are sound for the discrete step as simulated, see :mod:`iclsafe.dynamics`);
            an option for keeping a clearance of your own.
    """

    barriers: Sequence[Barrier]
    coordinates: Coordinates | None = None
    gamma: ClassK = field(default_factory=lambda: Linear(1.0))
    lift_gain: float = 1.0
    margin: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "barriers", tuple(self.barriers))
        if not self.barriers:
            raise ConfigurationError("a BarrierSet needs at least one barrier")
        dims = {b.dim for b in self.barriers}
        if len(dims) != 1:
            raise ConfigurationError(f"barriers of one BarrierSet must share a dimension, got {sorted(dims)}")
        if self.coordinates is not None and self.coordinates.dim not in dims:
            raise ConfigurationError(
                f"barriers have dimension {dims.pop()} but coordinates {self.coordinates.describe()} have {self.coordinates.dim}"
            )
        if not (isinstance(self.lift_gain, (int, float)) and np.isfinite(self.lift_gain) and self.lift_gain > 0):
            raise ConfigurationError(f"lift_gain must be positive and finite, got {self.lift_gain!r}")
        if not (isinstance(self.margin, (int, float)) and np.isfinite(self.margin) and self.margin >= 0):
            raise ConfigurationError(f"margin must be >= 0 and finite, got {self.margin!r}")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.barriers)

    def __len__(self) -> int:
        return len(self.barriers)
