r"""Joint speed limits ``|v_j| <= w_j`` as barriers of the position-level form the rows are written for.

A speed limit is a condition on the velocity, one derivative below the position barriers; the rows
(:mod:`iclsafe.dynamics`) keep the discrete lifting ``psi = (H(q) - H(q - dt v))/dt + lambda H(q)``
of a position barrier ``H`` at or below its target after every step. For the half-plane in one joint

.. math::  H^\pm(q) = \pm q_j - w_j / \varepsilon, \qquad \text{lifting gain } \lambda = \varepsilon,

that lifting is exactly (``H`` is affine, so the difference quotient is the joint's speed)

.. math::  \psi^\pm = \pm v_j - w_j \pm \varepsilon\, q_j .

So the rows' promise ``psi' <= T <= 0`` (kept by induction from a start with ``psi <= 0``, e.g. at
rest) is ``+-v_j <= w_j -+ eps q_j`` after every step: the speed limit, tilted by ``eps |q_j|``
(``1e-3 * 3 rad = 3e-3 rad/s`` at the default ``eps``). ``H <= 0`` itself only asks ``|q_j| <
w_j / eps`` (``1500 rad`` for ``w = 1.5 rad/s``), which nothing reaches. A smaller ``eps`` tilts less but
makes ``H`` large: at ``eps = 1e-4`` (``H ~ -1.5e4``) the rounding of ``H`` in ``(H(q') - H(q))/dt`` is
~1e-9 rad/s, which ``benchmarks/tightness.py`` saw as rows below the true step by 4e-9 of their scale
(gen3, icl); a larger one tilts more: at ``1e-2`` robust gen3 had 8 infeasible steps over 30 s, none at
``1e-3`` or ``1e-4``. The class-K function acts on
``psi``: with ``Linear(k)`` the speed may approach its limit as ``exp(-k t)``.

Nothing new is needed downstream: the rows of every dynamics form, their bounds over the parameter
box, the box rows, the feasibility oracles and the recordings treat these barriers as any other
joint half-plane. Their ``h`` (recorded and summarised as for every barrier) is ``H``, about
``-w_j / eps``; the speed margin is ``-psi``.

Why a speed limit: the filter's input is the least change of the nominal in one step, and it does
not see the speed that change leaves behind. Joints that no position barrier watches (a wrist's
roll, two joints turning against each other) can then spin up under the filter's corrections, and
the rows' bound on what the unknown parameters do over one step grows with the speeds; real arms
have rated joint speeds.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ConfigurationError
from .barrier_set import BarrierSet
from .class_k import ClassK, Linear
from .half_plane import HalfPlane
from .joint_positions import JointPositions, per_joint

SPEED_TILT = 1e-3
"""The default ``eps`` [1/s] (module doc): the limit moves by ``eps |q_j|``."""


class JointSpeedLimit(HalfPlane):
    """One side of one joint's speed limit: the half-plane ``+-q_j - w / eps <= 0`` of :func:`joint_speed_barriers`.

    A :class:`HalfPlane` in every respect (the rows and oracles see one); the type says that its set's lifting gain
    is the limit's scale (``w = eps * offset``), so a change of that gain is a change of the limit, not a tuning
    (:meth:`~iclsafe.scenarios.Scenario.check` leaves such a set's gains alone).

    Attributes:
        speed: ``w`` [rad/s or m/s].
    """

    def __init__(self, normal: NDArray[np.float64], speed: float, tilt: float, name: str) -> None:
        super().__init__(normal, speed / tilt, name=name)
        self.speed = float(speed)


def joint_speed_barriers(
    joints: Sequence[str],
    speed_limit: float | ArrayLike,
    *,
    gamma: ClassK | None = None,
    tilt: float = SPEED_TILT,
) -> BarrierSet:
    """Two barriers per joint, ``v_j <= w_j`` (``{joint}_speed_max``) and ``-v_j <= w_j`` (``{joint}_speed_min``), as the
    half-planes ``+-q_j - w_j / tilt <= 0`` with lifting gain ``tilt`` (module doc).

    Args:
        joints: Hinge or slide joints of the model (read as :class:`JointPositions`).
        speed_limit: ``w_j > 0`` [rad/s or m/s], one for every joint or one per joint (shape ``(len(joints),)``).
        gamma: Class-K function of the speed margin (default ``Linear(50)``: within ``dt`` of the limit in ``~1/50 s``).
        tilt: ``eps`` in ``[1e-6, 0.1]`` [1/s], the limit's tilt with the joint's position (module doc).

    Raises:
        ConfigurationError: A limit that is not positive and finite, a wrong count, repeated joints, a bad ``tilt``.
    """
    joints = list(joints)
    if not joints or len(set(joints)) != len(joints):
        raise ConfigurationError(f"joints must be distinct and at least one, got {joints}")
    limits = per_joint(speed_limit, joints, "speed_limit", positive=True)
    if not (isinstance(tilt, (int, float)) and np.isfinite(tilt) and 1e-6 <= tilt <= 0.1):
        raise ConfigurationError(
            f"tilt must be in [1e-6, 0.1] 1/s (the limit moves by tilt * |q_j|; below 1e-6 the rounding of w / tilt in the "
            f"rows' difference quotient grows past 1e-7 of the speed), got {tilt!r}"
        )
    barriers = []
    for j, name in enumerate(joints):
        e = np.zeros(len(joints))
        e[j] = 1.0
        barriers.append(JointSpeedLimit(e, float(limits[j]), tilt, name=f"{name}_speed_max"))
        barriers.append(JointSpeedLimit(-e, float(limits[j]), tilt, name=f"{name}_speed_min"))
    return BarrierSet(barriers, JointPositions(joints), gamma=gamma or Linear(50.0), lift_gain=float(tilt))
