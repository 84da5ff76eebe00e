"""The row kernels' dispatch on a compiled barrier's ``kind``: generated, do not edit.

Written by ``python -m iclsafe.barriers._dispatch_source`` from the registered compiled barriers
(see that module for why it is checked-in source and not generated at run time);
``tests/test_dispatch_source.py`` fails when this file is not what it would write.
"""

from .._jit import jit
from .half_plane import half_plane_value as value_0  # HalfPlane
from .half_plane import half_plane_gradient as gradient_0  # HalfPlane
from .half_plane import half_plane_bounds as bounds_0  # HalfPlane
from .parabola import parabola_value as value_1  # Parabola
from .parabola import parabola_gradient as gradient_1  # Parabola
from .parabola import parabola_bounds as bounds_1  # Parabola
from .disk import disk_value as value_2  # KeepOutDisk
from .disk import disk_gradient as gradient_2  # KeepOutDisk
from .disk import disk_bounds as bounds_2  # KeepOutDisk
from .capsule import capsule_value as value_3  # KeepOutCapsule
from .capsule import capsule_gradient as gradient_3  # KeepOutCapsule
from .capsule import capsule_bounds as bounds_3  # KeepOutCapsule

KINDS = (0, 1, 2, 3)
"""The kinds compiled into the dispatch, in increasing order."""


@jit
def barrier_value(kind, params, y, k):  # type: ignore[no-untyped-def]
    if kind == 0:
        return value_0(params, y, k)
    if kind == 1:
        return value_1(params, y, k)
    if kind == 2:
        return value_2(params, y, k)
    return value_3(params, y, k)


@jit
def barrier_gradient(kind, params, y, k, g):  # type: ignore[no-untyped-def]
    if kind == 0:
        gradient_0(params, y, k, g)
        return
    if kind == 1:
        gradient_1(params, y, k, g)
        return
    if kind == 2:
        gradient_2(params, y, k, g)
        return
    gradient_3(params, y, k, g)


@jit
def derivative_bounds(kind, params, y, k, radius):  # type: ignore[no-untyped-def]
    if kind == 0:
        return bounds_0(params, y, k, radius)
    if kind == 1:
        return bounds_1(params, y, k, radius)
    if kind == 2:
        return bounds_2(params, y, k, radius)
    return bounds_3(params, y, k, radius)
