"""Desired trajectories for the nominal tracking controllers."""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ConfigurationError


class ReferenceSample(NamedTuple):
    """Desired position, velocity and acceleration at one time, each shape ``(k,)``."""

    position: NDArray[np.float64]
    velocity: NDArray[np.float64]
    acceleration: NDArray[np.float64]


class Reference(ABC):
    """A twice-differentiable desired trajectory ``r(t)`` in ``R^k``."""

    dim: int

    @abstractmethod
    def __call__(self, t: float) -> ReferenceSample:
        """Sample at time ``t`` [s]."""

    def sample_many(self, times: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Positions, velocities, accelerations at every time, each shape ``(n, k)``.

        Controllers tabulate their reference once per run with this, so the per-step
        loop only reads a row. Override with a vectorised version when it matters.
        """
        samples = [self(float(t)) for t in times]
        return tuple(np.array([s[i] for s in samples]).reshape(len(times), -1) for i in range(3))  # type: ignore[return-value]

    def path(self, duration: float, n: int = 2000) -> NDArray[np.float64]:
        """Positions at ``n`` times over ``[0, duration]``, shape ``(n, k)`` (for drawing)."""
        return self.sample_many(np.linspace(0.0, duration, n))[0]


class EllipticSpiral(Reference):
    r"""An ellipse whose size grows linearly, optionally up to a cap:

    .. math::  r(t) = c + s(t)\,[a\cos(\omega t + \varphi),\ b\sin(\omega t + \varphi)],
               \qquad s(t) = \min(g\,t,\ s_{max}).

    The paper's Section VI reference is ``radii=(2, 1), omega=1, growth=0.27``
    (no cap). With a cap it becomes a steady ellipse after ``rho_max / g`` seconds.

    Args:
        radii: ``(a, b)`` [m per unit of s].
        omega: Angular rate [rad/s].
        growth: ``g`` [1/s], ``> 0``.
        max_scale: ``rho_max`` (``inf`` for a pure spiral).
        center: ``c``, shape ``(2,)``.
        phase: ``varphi`` [rad].
    """

    dim = 2

    def __init__(
        self,
        radii: ArrayLike = (1.0, 1.0),
        omega: float = 1.0,
        growth: float = 0.1,
        max_scale: float = np.inf,
        center: ArrayLike = (0.0, 0.0),
        phase: float = 0.0,
    ) -> None:
        self.radii = np.asarray(radii, dtype=float)
        self.center = np.asarray(center, dtype=float)
        if self.radii.shape != (2,) or self.center.shape != (2,):
            raise ConfigurationError(f"radii and center must have shape (2,), got {self.radii.shape} and {self.center.shape}")
        if not (np.isfinite(omega) and np.isfinite(growth) and growth > 0 and max_scale > 0):
            raise ConfigurationError(
                f"need finite omega, growth > 0 and max_scale > 0, got omega={omega!r} growth={growth!r} max_scale={max_scale!r}"
            )
        self.omega = float(omega)
        self.growth = float(growth)
        self.max_scale = float(max_scale)
        self.phase = float(phase)

    def __call__(self, t: float) -> ReferenceSample:
        w = self.omega
        a = w * t + self.phase
        e = self.radii * np.array([np.cos(a), np.sin(a)])
        de = w * self.radii * np.array([-np.sin(a), np.cos(a)])
        dde = -(w * w) * e
        if self.growth * t < self.max_scale:
            s, ds = self.growth * t, self.growth
        else:
            s, ds = self.max_scale, 0.0
        return ReferenceSample(self.center + s * e, ds * e + s * de, 2.0 * ds * de + s * dde)

    def sample_many(self, times: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        t = np.asarray(times, dtype=float)[:, None]
        w = self.omega
        a = w * t + self.phase
        e = self.radii * np.hstack([np.cos(a), np.sin(a)])
        de = w * self.radii * np.hstack([-np.sin(a), np.cos(a)])
        dde = -(w * w) * e
        growing = self.growth * t < self.max_scale
        s = np.where(growing, self.growth * t, self.max_scale)
        ds = np.where(growing, self.growth, 0.0)
        return self.center + s * e, ds * e + s * de, 2.0 * ds * de + s * dde


class JointSinusoids(Reference):
    r"""One sinusoid per coordinate: :math:`r_j(t) = c_j + A_j \sin(\omega_j t + \varphi_j)`.

    A generic joint-space reference for any model (``ComputedTorque`` tracks it): choose
    amplitudes that reach past the joint limits and barriers to see the filter act. The
    amplitude ramps up over ``ramp`` seconds with the quintic ``g(x) = 10x^3 - 15x^4 + 6x^5``,
    ``x = min(t / ramp, 1)`` (position, velocity and acceleration continuous), so the start is
    at rest at the centre.

    Args:
        center: ``c``, shape ``(k,)`` [rad or m].
        amplitude: ``A``, shape ``(k,)`` (or a scalar for all).
        omega: ``omega`` [rad/s], shape ``(k,)`` or scalar, ``> 0`` wherever the amplitude is not 0 (a coordinate of
            amplitude 0 stays at its centre, whatever its omega).
        phase: ``varphi`` [rad], shape ``(k,)`` or scalar.
        ramp: Seconds over which the amplitude grows from 0 (``> 0``).
    """

    def __init__(
        self,
        center: ArrayLike,
        amplitude: ArrayLike,
        omega: ArrayLike = 1.0,
        phase: ArrayLike = 0.0,
        ramp: float = 2.0,
    ) -> None:
        c = np.atleast_1d(np.asarray(center, dtype=float))
        k = c.size
        shapes = {}
        for name, value in (("amplitude", amplitude), ("omega", omega), ("phase", phase)):
            arr = np.broadcast_to(np.asarray(value, dtype=float), (k,)) if np.ndim(value) == 0 else np.asarray(value, dtype=float)
            if arr.shape != (k,) or not np.all(np.isfinite(arr)):
                raise ConfigurationError(f"JointSinusoids {name} must be finite with shape ({k},) or a scalar, got {value!r}")
            shapes[name] = arr.astype(float)
        if c.ndim != 1 or not np.all(np.isfinite(c)):
            raise ConfigurationError(f"JointSinusoids center must be a finite vector, got {center!r}")
        still = shapes["amplitude"] == 0.0  # a coordinate held at its centre needs no frequency
        if np.any((shapes["omega"] <= 0) & ~still):
            bad = np.flatnonzero((shapes["omega"] <= 0) & ~still).tolist()
            raise ConfigurationError(
                f"JointSinusoids omega must be > 0 where the amplitude is not 0, got omega {omega!r} "
                f"(coordinates {bad}; an amplitude of 0 holds a coordinate at its centre with any omega)"
            )
        if not (np.isfinite(ramp) and ramp > 0):
            raise ConfigurationError(f"JointSinusoids ramp must be positive and finite, got {ramp!r}")
        self.dim = k
        self.center = c
        self.amplitude, self.omega, self.phase = shapes["amplitude"], shapes["omega"], shapes["phase"]
        self.ramp = float(ramp)

    def __call__(self, t: float) -> ReferenceSample:
        p, v, a = self.sample_many(np.array([t], dtype=float))
        return ReferenceSample(p[0], v[0], a[0])

    def sample_many(self, times: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        t = np.asarray(times, dtype=float)[:, None]
        w, A = self.omega, self.amplitude
        ang = w * t + self.phase
        x = np.minimum(t / self.ramp, 1.0)
        g = x**3 * (10.0 - 15.0 * x + 6.0 * x * x)
        dg = 30.0 * x * x * (1.0 - x) ** 2 / self.ramp
        ddg = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / self.ramp**2
        s, c = np.sin(ang), np.cos(ang)
        pos = self.center + A * g * s
        vel = A * (dg * s + g * w * c)
        acc = A * (ddg * s + 2.0 * dg * w * c - g * w * w * s)
        return pos, vel, acc


class TimeScaled(Reference):
    r"""Another reference run at ``speed`` times its pace: :math:`r_s(t) = r(k t)`, so
    :math:`\dot r_s(t) = k\,\dot r(k t)` and :math:`\ddot r_s(t) = k^2\,\ddot r(k t)` (``k = speed``).

    The same path, slower for ``k < 1``: the tracking controller then asks for smaller velocities and
    accelerations, which is what ``iclsafe check`` tries when a start is infeasible for the robust filter.
    Works for any :class:`Reference` (it samples the wrapped one at the scaled times).

    Args:
        reference: The reference to slow down (or speed up).
        speed: ``k > 0``; ``0.5`` is half as fast.
    """

    def __init__(self, reference: Reference, speed: float) -> None:
        if not isinstance(reference, Reference):
            raise ConfigurationError(f"TimeScaled needs a Reference, got {type(reference).__name__}")
        if isinstance(speed, bool) or not (isinstance(speed, (int, float, np.floating, np.integer)) and np.isfinite(speed) and speed > 0):
            raise ConfigurationError(f"TimeScaled speed must be positive and finite, got {speed!r}")
        self.reference = reference
        self.speed = float(speed)
        self.dim = reference.dim

    def __call__(self, t: float) -> ReferenceSample:
        k = self.speed
        r = self.reference(k * t)
        return ReferenceSample(r.position, k * r.velocity, (k * k) * r.acceleration)

    def sample_many(self, times: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        k = self.speed
        p, v, a = self.reference.sample_many(k * np.asarray(times, dtype=float))
        return p, k * v, (k * k) * a
