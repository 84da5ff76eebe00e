"""Position-level barrier function candidates ``h(y) <= 0`` (the paper's sign: nonpositive is safe)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from .surface import Surface


class Barrier(ABC):
    r"""A scalar, twice continuously differentiable barrier candidate on ``R^k``.

    ``y`` are the coordinates the barrier is written in: the paper-form state ``x``,
    or a point chosen by a :class:`~iclsafe.barriers.coordinates.Coordinates` map of a
    MuJoCo model (a site position, some joint positions). The safe set of this
    barrier is :math:`\{y : h(y) \le 0\}`.

    Subclasses implement :meth:`value`, :meth:`gradient` and :meth:`hessian`; the
    constraint rows of :mod:`iclsafe.dynamics` are built from these, plus
    :meth:`derivative_bounds` for curved barriers: the discrete-step rows bound what the
    barrier does over one physics step with bounds on its derivatives near ``y``.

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

    certified: bool = True
    """The :meth:`derivative_bounds` are true bounds (``False``: only an estimate, see there)."""

    def derivative_bounds(self, y: NDArray[np.float64], radius: float) -> tuple[float, float, float]:
        r"""Bounds ``(G1, G2, G3)`` over the ball ``||y' - y|| <= radius``:

        :math:`\|\nabla h(y')\| \le G_1`, :math:`\|\nabla^2 h(y')\|_2 \le G_2` and
        :math:`|\nabla^3 h(y')[e, e, e]| \le G_3` for unit ``e`` (the third derivative as a
        symmetric trilinear form). ``inf`` where no bound exists (e.g. a singularity inside
        the ball).

        The discrete-step rows use them to bound the second- and third-order remainder of
        ``h`` along one physics step (:mod:`iclsafe.dynamics.euler_lagrange_rows`). Built-in
        barriers give exact bounds. This default, for barriers that do not override it, is
        an *estimate* (``certified = False``): twice the largest Hessian norm at ``y`` and
        at the ``2k`` points ``y +- radius e_j``, and the largest change of the Hessian
        between them divided by the distance, doubled. Override it with a derived bound
        for a guarantee.
        """
        y = np.asarray(y, dtype=float)
        k = y.size
        points = [y] + [y + s * radius * e for e in np.eye(k) for s in (1.0, -1.0)] if radius > 0 else [y]
        hessians = [np.asarray(self.hessian(p), dtype=float) for p in points]
        gradients = [float(np.linalg.norm(self.gradient(p))) for p in points]
        g2 = max(float(np.linalg.norm(H, 2)) for H in hessians)
        g3 = 0.0
        if radius > 0:
            g3 = max(float(np.linalg.norm(H - hessians[0], 2)) / radius for H in hessians[1:])
        return 2.0 * max(gradients) + 2.0 * g2 * radius, 2.0 * g2, 2.0 * g3

    def boundary(
        self, lower: NDArray[np.float64], upper: NDArray[np.float64], n: int = 400
    ) -> list[NDArray[np.float64]]:
        """Polylines of the zero level ``h = 0`` inside the box ``[lower, upper]``, for drawing.

        Only planar (``k = 2``) barriers draw; the default draws nothing.

        Returns:
            A list of arrays of shape ``(n_i, k)``.
        """
        return []

    def surfaces(self, lower: NDArray[np.float64], upper: NDArray[np.float64]) -> list[Surface]:
        """The zero level inside the box ``[lower, upper]`` as drawing primitives (planar barriers only).

        The recorder extrudes them out of the drawing plane; the default draws none
        (the outline from :meth:`boundary` is drawn for every barrier).
        """
        return []

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r})"


class CompiledBarrier(Barrier):
    """A barrier whose formulas are compiled kernels, written once beside its class (the built-ins).

    A subclass sets ``kind`` (its code in the row kernels' dispatch, an integer no other compiled
    barrier uses), the four kernels (``@jit`` functions at the top level of its module) and, in
    ``__init__``, ``params``: its parameters packed into one row of floats (any length: the rows'
    table is as wide as its longest row, zero-padded). Defining the class registers it
    (:attr:`registry`); the dispatch the row kernels call is generated from the registry as
    checked-in source (``python -m iclsafe.barriers._dispatch_source``, see
    :mod:`iclsafe.barriers.dispatch`), so a new compiled barrier is its own file, its export in
    ``iclsafe.barriers`` and the regenerated dispatch. The Python methods below call the same kernels the rows call,
    so each formula exists once.

    Kernel signatures (``y`` shape ``(k,)``):

    - ``value_kernel(params, y, k) -> h``;
    - ``gradient_kernel(params, y, k, g)`` writes ``dh/dy`` into ``g`` ``(k,)``;
    - ``hessian_kernel(params, y, k, H)`` writes ``d2h/dy2`` into ``H`` ``(k, k)``;
    - ``bounds_kernel(params, y, k, radius) -> (G1, G2, G3)``, as :meth:`Barrier.derivative_bounds`.
    """

    kind: ClassVar[int]
    value_kernel: ClassVar[Callable[..., Any]]
    gradient_kernel: ClassVar[Callable[..., Any]]
    hessian_kernel: ClassVar[Callable[..., Any]]
    bounds_kernel: ClassVar[Callable[..., Any]]
    params: NDArray[np.float64]

    registry: ClassVar[dict[int, type["CompiledBarrier"]]] = {}
    """Every subclass that sets its own ``kind``, by kind: what the row kernels' dispatch is generated
    from (:mod:`iclsafe.barriers.dispatch`). Defining the class registers it."""

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if "kind" not in cls.__dict__:
            return  # (a subclass of a compiled barrier shares its kind)
        from ..exceptions import ConfigurationError

        missing = [name for name in ("value_kernel", "gradient_kernel", "hessian_kernel", "bounds_kernel") if not hasattr(cls, name)]
        if missing:
            raise ConfigurationError(f"compiled barrier {cls.__name__} sets kind {cls.kind} but has no {', '.join(missing)}")
        taken = CompiledBarrier.registry.get(cls.kind)
        if taken is not None and taken.__qualname__ != cls.__qualname__:
            raise ConfigurationError(
                f"compiled barrier {cls.__name__}: kind {cls.kind} is {taken.__name__}'s; the kinds in use are "
                f"{sorted(CompiledBarrier.registry)}, take another"
            )
        CompiledBarrier.registry[cls.kind] = cls

    def value(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        y = np.asarray(y, dtype=float)
        kernel, params, k = type(self).value_kernel, self.params, self.dim
        if y.ndim == 1:
            return np.float64(kernel(params, np.ascontiguousarray(y), k))  # type: ignore[return-value]
        flat = np.ascontiguousarray(y.reshape(-1, k))
        return np.array([kernel(params, point, k) for point in flat], dtype=float).reshape(y.shape[:-1])

    def gradient(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        g = np.zeros(self.dim)
        type(self).gradient_kernel(self.params, np.ascontiguousarray(y, dtype=float), self.dim, g)
        return g

    def hessian(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        H = np.zeros((self.dim, self.dim))
        type(self).hessian_kernel(self.params, np.ascontiguousarray(y, dtype=float), self.dim, H)
        return H

    def evaluate_into(self, y: NDArray[np.float64], gradient: NDArray[np.float64], hessian: NDArray[np.float64]) -> float:
        point = np.ascontiguousarray(y, dtype=float)
        cls = type(self)
        cls.gradient_kernel(self.params, point, self.dim, gradient)
        cls.hessian_kernel(self.params, point, self.dim, hessian)
        return float(cls.value_kernel(self.params, point, self.dim))

    def derivative_bounds(self, y: NDArray[np.float64], radius: float) -> tuple[float, float, float]:
        g1, g2, g3 = type(self).bounds_kernel(self.params, np.ascontiguousarray(y, dtype=float), self.dim, float(radius))
        return float(g1), float(g2), float(g3)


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
