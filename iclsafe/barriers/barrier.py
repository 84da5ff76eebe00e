"""Position-level barrier function candidates ``h(y) <= 0`` (the paper's sign: nonpositive is safe)."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import NDArray


class Barrier(ABC):
    r"""A scalar, twice continuously differentiable barrier candidate on ``R^k``.

    ``y`` are the coordinates the barrier is written in: the paper-form state ``x``,
    or a point chosen by a :class:`~iclsafe.barriers.coordinates.Coordinates` map of a
    MuJoCo model (a site position, some joint positions). The safe set of this
    barrier is :math:`\{y : h(y) \le 0\}`.

    Subclasses implement :meth:`value`, :meth:`gradient` and :meth:`hessian`; the
    constraint rows of :mod:`iclsafe.dynamics` are built from these alone.

    Attributes:
        name: Label used in recordings and summaries.
        dim: ``k``, the dimension of ``y``.
        linear: ``h`` is affine in ``y`` (constant gradient, zero Hessian); the rows then
            evaluate all linear barriers of a set in one product.
    """

    name: str
    dim: int
    linear: bool = False

    @abstractmethod
    def value(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """``h(y)``; ``y`` has shape ``(..., k)``, the result shape ``(...)``."""

    @abstractmethod
    def gradient(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """``dh/dy`` at ``y`` (shape ``(k,)``), shape ``(k,)``."""

    @abstractmethod
    def hessian(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """``d^2h/dy^2`` at ``y`` (shape ``(k,)``), shape ``(k, k)``."""

    def evaluate(self, y: NDArray[np.float64]) -> tuple[float, NDArray[np.float64], NDArray[np.float64]]:
        """``(h, dh, d2h)`` at one point; override to share work between the three."""
        return float(self.value(y)), self.gradient(y), self.hessian(y)

    def evaluate_into(self, y: NDArray[np.float64], gradient: NDArray[np.float64], hessian: NDArray[np.float64]) -> float:
        """``h(y)``, writing ``dh/dy`` into ``gradient`` (``(k,)``) and ``d2h/dy2`` into ``hessian`` (``(k, k)``).

        The per-step form used by the constraint rows (no allocation); override it for speed.
        """
        value, g, H = self.evaluate(y)
        gradient[:] = g
        hessian[:] = H
        return value

    def boundary(
        self, lower: NDArray[np.float64], upper: NDArray[np.float64], n: int = 400
    ) -> list[NDArray[np.float64]]:
        """Polylines of the zero level ``h = 0`` inside the box ``[lower, upper]``, for drawing.

        Only planar (``k = 2``) barriers draw; the default draws nothing.

        Returns:
            A list of arrays of shape ``(n_i, k)``.
        """
        return []

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


def clip_to_box(
    points: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray[np.float64]
) -> list[NDArray[np.float64]]:
    """Split a polyline into the runs of points that lie inside the box ``[lower, upper]``."""
    inside = np.all((points >= lower - 1e-12) & (points <= upper + 1e-12), axis=1)
    runs: list[NDArray[np.float64]] = []
    start = None
    for i, ok in enumerate(inside):
        if ok and start is None:
            start = i
        elif not ok and start is not None:
            if i - start >= 2:
                runs.append(points[start:i])
            start = None
    if start is not None and len(points) - start >= 2:
        runs.append(points[start:])
    return runs
