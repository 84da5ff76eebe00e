r"""Integral concurrent learning (ICL), exact in discrete time.

The estimator is fed one increment of the data equation per physics step,

.. math::  z_k = Y_k\,\theta + e_k, \qquad Y_k \in \mathbb{R}^{n\times p},\; z_k\in\mathbb{R}^n,

where ``e_k`` is round-off only when the plant is stepped the way the data equation
assumes (``iclsafe.dynamics`` builds ``Y_k, z_k`` that way). Over a window of
``W = window / dt`` steps the windowed integrals are exact sums,
:math:`\mathcal{Y}_j = \sum_{k\in W_j} Y_k`, :math:`\mathcal{Z}_j = \sum_{k\in W_j} z_k`
(eq. 4-6), sampled every ``sample_period``. The running sums

.. math::  S = \sum_j \mathcal{Y}_j^T\mathcal{Y}_j, \qquad r = \sum_j \mathcal{Y}_j^T\mathcal{Z}_j

keep the whole history in ``O(p^2)`` memory, so ``lambda_min(S)`` never decreases.

Update law (eq. 7): :math:`\dot{\hat\theta} = k_{CL}(r - S\hat\theta)`. ``S`` and ``r`` are
constant between samples, so each physics step applies the *exact* solution of this
linear ODE over ``dt``, computed on the eigenbasis :math:`S = V\,\mathrm{diag}(l)\,V^T`:

.. math::
    \hat\theta_{k+1} = A\hat\theta_k + c,\quad
    A = V e^{-k_{CL} l\,dt} V^T,\quad
    c = V\,\mathrm{diag}\!\big(k_{CL}\,dt\,\varphi_1(k_{CL} l\,dt)\big)V^T r,\quad
    \varphi_1(x) = \frac{1-e^{-x}}{x}.

With exact data the error obeys :math:`\tilde\theta_{k+1} = A\tilde\theta_k` and
:math:`\|A\| = e^{-k_{CL}\lambda_{min} dt}`, which is Lemma 1 (eq. 9-10) in discrete time,
for any gain (no step-size limit, unlike explicit Euler). The certificate is

.. math::
    \tilde\theta_{UB,k+1} = e^{-k_{CL}\lambda_{min}dt}\,\tilde\theta_{UB,k} + b,
    \qquad \tilde\theta_{UB,0} = \bar\vartheta,

where ``b`` is zero for exact arithmetic and otherwise bounds what floating point adds:
the data residual (``data_tolerance`` relative to the size of each increment), the
rounding of the window sums, of ``S`` and of its eigendecomposition, and of the update
itself. Without ``b``, ``theta_UB`` would decay below the round-off floor of
``||theta_tilde||`` on a long run and the certificate would silently become false; with
it, ``theta_UB`` settles at that floor (about ``data_tolerance * theta_bar * cond(S)``).

**Transported set** (:mod:`iclsafe.estimator.transported`): the estimator also keeps
``Phi_k = A_{k-1} ... A_0`` on the eigenbasis of the last sample, and
:meth:`ICLEstimator.transported_set` gives ``theta - theta_hat_k in Phi_k (Theta - theta_hat_0)``
plus a rounding ball (:mod:`iclsafe.estimator.transported`).

**Self-check.** While the assumptions hold, each increment satisfies ``z_k = Y_k theta`` up to
round-off, so ``||z_k - Y_k theta_hat_k|| <= ||Y_k||_F theta_UB,k + tol_k`` with
``tol_k = data_tolerance (||z_k|| + theta_bar ||Y_k||_F)`` plus the rounding of the residual
itself. A failure proves the certificate false (the truth changed, or the model is wrong):
the estimator then forgets its data and restarts from its current estimate projected into
``Theta``, and records the event in :attr:`ICLEstimator.resets`. The restarted certificate is
``theta_UB = max over t in Theta of ||t - theta_hat||`` (:meth:`ParameterSet.farthest_distance`), not
``vartheta_bar``: ``vartheta_bar`` bounds the error of ``theta_hat_0`` against the truth *at the start*
(Assumption 1), and a truth that changed may be anywhere in ``Theta``, farther from the estimate than
that (the paper example's ``theta_1`` moved from 5 to -30 is 36 from the estimate there, against
``vartheta_bar = 22``: with ``vartheta_bar`` the restarted certificate was false on every step and the icl
filter left the safe set). With the farthest distance the icl context is ``Theta``'s box, so the
filter's bounds are the robust ones from the next step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ConfigurationError, require
from ..parameters import ParameterSet
from . import _kernels as _KE
from .transported import TransportedSet

_EPS = float(np.finfo(float).eps)

MAX_GAIN_STEP = 1.0 / math.sqrt(_EPS)
"""Largest accepted ``k_CL * dt`` (about 6.7e7).

The exact update applies the weight ``k_CL dt phi1(k_CL dt l)`` to ``r`` along each
eigenvector of ``S``; along a direction the data have not excited yet (``l`` at the
rounding level of ``S``) that weight is ``k_CL dt`` itself, and what it multiplies is
rounding (``~eps ||S|| theta_bar`` per step). Up to ``k_CL dt = 1/sqrt(eps)`` that stays
below ``sqrt(eps) ||S|| theta_bar`` per step, which the certificate's floating-point term
absorbs with the bound staying near its start; beyond it the amplified rounding makes the
certificate climb above ``vartheta_bar`` and can carry ``theta_hat`` out of ``Theta``
(measured on the point mass: ``k_CL = 1e12`` at 1 ms lifts ``theta_UB`` 10 % above its
start, 1e25 moves ``theta_hat`` to 7e4). Nothing is gained there either: once
``k_CL dt lambda_min >= 40`` every excited direction already converges in one step.
"""


@dataclass(frozen=True)
class UpdateEvent:
    """What one :meth:`ICLEstimator.update` did.

    Attributes:
        accepted: The data increment was used (``False``: it was not finite and was skipped).
        reset_residual: When the self-check found the certificate false on this step's data
            and restarted it: the residual ``||z_k - Y_k theta_hat_k||``; else ``None``.
        reset_threshold: The bound the residual broke, with the residual; else ``None``.
    """

    accepted: bool
    reset_residual: float | None = None
    reset_threshold: float | None = None

    @property
    def reset(self) -> bool:
        """The certificate was restarted on this step."""
        return self.reset_residual is not None


_ACCEPTED = UpdateEvent(accepted=True)
_REFUSED = UpdateEvent(accepted=False)


def is_real_scalar(value: object) -> bool:
    """``value`` is a real number: Python ``int``/``float`` or a NumPy integer/floating scalar, not a ``bool``."""
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def steps_in(duration: float, dt: float, name: str) -> int:
    """Number of physics steps in ``duration`` [s]; it must be a positive whole multiple of ``dt`` [s].

    Python and NumPy real scalars are accepted (``np.float32(0.5)``, ``np.int64(2)``);
    ``bool`` is refused (``run(True)`` is not one second). The whole-multiple test allows
    the rounding of the value's own type (float32 durations carry ~1e-7 relative error).

    Raises:
        ConfigurationError: Not a real number, not positive and finite, or not a whole
            number of steps (the message gives the nearest valid value).
    """
    require(
        is_real_scalar(duration) and bool(np.isfinite(duration)) and duration > 0,
        f"{name} must be positive and finite, got {duration!r}",
    )
    resolution = float(np.finfo(duration.dtype).eps) if isinstance(duration, np.floating) else 0.0
    value = float(duration)
    n = int(round(value / dt))
    require(
        n >= 1 and abs(n * dt - value) <= max(1e-9, 4 * resolution) * max(value, dt),
        f"{name}={value!r} s is not a whole number of physics steps of dt={dt!r} s "
        f"(nearest valid value: {max(n, 1) * dt!r} s)",
    )
    return n


def phi1(x: ArrayLike) -> NDArray[np.float64]:
    """``(1 - exp(-x)) / x`` per entry for ``x >= 0``, equal to 1 at ``x = 0``; stable for small ``x`` (the estimator's
    own :func:`~iclsafe.estimator._kernels.phi1`, entry by entry)."""
    values = np.asarray(x, dtype=float)
    return np.array([_KE.phi1(float(v)) for v in values.ravel()]).reshape(values.shape)


class ICLEstimator:
    r"""Standalone ICL estimator with the error certificate ``theta_UB`` of Lemma 1.

    Args:
        n_equations: Rows ``n`` of each data increment ``Y_k`` (``nv`` for a MuJoCo model,
            the state dimension for the paper form).
        dt: Physics step [s]; one :meth:`update` per step.
        window: Integration window ``Delta t`` [s], a whole number of steps.
        sample_period: ``T_s`` [s] between samples of the windowed integrals, a whole
            number of steps.
        gain: Adaptation gain ``k_CL > 0`` [1/(unit of S * s)]. Give ``gain`` or ``rate``.
        rate: A scale-free way to set the gain [1/s]: at every sample
            ``k_CL = rate * N / lambda_max(S)`` (capped at ``1/sqrt(eps) / dt``), i.e. the gain
            normalised by the mean excitation of one sample (``lambda_max(S) / N``). The
            best-excited direction then converges at ``rate * N`` [1/s] whatever the units and
            size of the data, so a 0.06 kg arm and a 2 kg arm learn with the same setting. The
            gain is constant between samples, so the exact update and Lemma 1 hold as for a
            fixed gain.
        theta_hat_0: Initial estimate, shape ``(p,)``; must lie in ``parameter_set``.
        parameter_set: ``Theta`` of Assumption 1.
        vartheta_bar: Bound on ``||theta_hat_0 - theta||`` for the truth at the start (Assumption 1); the
            certificate starts here. Defaults to the diameter of ``parameter_set`` (which bounds it for any
            member). A restart by the self-check does not reuse it: the truth may have moved anywhere in
            ``Theta`` (:meth:`ParameterSet.farthest_distance`, module docstring).
        data_tolerance: Relative accuracy ``eps`` of each data increment:
            ``||z_k - Y_k theta|| <= eps (||z_k|| + theta_bar ||Y_k||_F)``. Round-off of the
            simulator is ~1e-16; 0 leaves only the rounding terms, so ``theta_UB``
            then equals eq. 10 to within a few ulps until it nears the round-off floor.
        theta_names: Names of the parameters, for messages and recordings.
        self_check: Check every increment against the certificate and restart on a failure
            (module docstring). ``False`` only to demonstrate what an unchecked certificate does.
    """

    def __init__(
        self,
        *,
        n_equations: int,
        dt: float,
        window: float,
        sample_period: float,
        gain: float | None = None,
        theta_hat_0: ArrayLike,
        parameter_set: ParameterSet,
        vartheta_bar: float | None = None,
        data_tolerance: float = 1e-10,
        theta_names: Sequence[str] | None = None,
        rate: float | None = None,
        self_check: bool = True,
    ) -> None:
        require(
            is_real_scalar(dt) and bool(np.isfinite(dt)) and dt > 0,
            f"dt must be positive and finite, got {dt!r}",
        )
        self.dt = float(dt)
        self.window_steps = steps_in(window, self.dt, "window (Delta t)")
        self.sample_steps = steps_in(sample_period, self.dt, "sample_period (T_s)")
        require(
            (gain is None) != (rate is None),
            f"give exactly one of gain (k_CL) and rate (1/s), got gain={gain!r} rate={rate!r}",
        )
        for name, value in (("gain (k_CL)", gain), ("rate", rate)):
            require(
                value is None or (is_real_scalar(value) and bool(np.isfinite(value)) and value > 0),
                f"{name} must be positive and finite, got {value!r}",
            )
        if gain is not None:
            require(
                float(gain) * self.dt <= MAX_GAIN_STEP,
                f"gain (k_CL)={float(gain):g} is too large for dt={self.dt:g} s: k_CL*dt={float(gain) * self.dt:.3g} exceeds "
                f"1/sqrt(eps)={MAX_GAIN_STEP:.3g}, where the exact update amplifies rounding in directions the data have not "
                f"excited yet enough to lift theta_UB above its start; use k_CL <= {MAX_GAIN_STEP / self.dt:.3g}",
            )
        self.rate = None if rate is None else float(rate)
        self.gain = 0.0 if gain is None else float(gain)
        p = parameter_set.dim
        theta0 = np.asarray(theta_hat_0, dtype=float)
        require(theta0.shape == (p,), f"theta_hat_0 must have shape ({p},), got {theta0.shape}")
        require(bool(np.all(np.isfinite(theta0))), f"theta_hat_0 must be finite, got {theta0.tolist()}")
        if not parameter_set.contains(theta0):
            raise ConfigurationError(
                f"theta_hat_0={theta0.tolist()} lies outside Theta={parameter_set.describe()}; "
                "Lemma 1 needs the initial estimate in Theta"
            )
        if vartheta_bar is None:
            vartheta_bar = parameter_set.diameter
        require(
            is_real_scalar(vartheta_bar) and bool(np.isfinite(vartheta_bar)) and vartheta_bar > 0,
            f"vartheta_bar must be positive and finite, got {vartheta_bar!r}",
        )
        require(
            is_real_scalar(data_tolerance) and bool(np.isfinite(data_tolerance)) and data_tolerance >= 0,
            f"data_tolerance must be >= 0 and finite, got {data_tolerance!r}",
        )
        require(
            isinstance(n_equations, (int, np.integer)) and not isinstance(n_equations, (bool, np.bool_)) and n_equations >= 1,
            f"n_equations must be an integer >= 1, got {n_equations!r}",
        )
        names = tuple(theta_names) if theta_names is not None else tuple(f"theta_{j}" for j in range(p))
        require(len(names) == p, f"theta_names has {len(names)} names for {p} parameters")

        require(isinstance(self_check, (bool, np.bool_)), f"self_check must be True or False, got {self_check!r}")
        self.self_check = bool(self_check)
        self.parameter_set = parameter_set
        self.theta_names = names
        self.n_equations = int(n_equations)
        self.vartheta_bar = float(vartheta_bar)
        self.data_tolerance = float(data_tolerance)
        self.theta_hat_0 = theta0.copy()
        self._theta_bar = parameter_set.norm_bound
        n, W = self.n_equations, self.window_steps
        self._Y_ring = np.zeros((W, n, p))
        self._z_ring = np.zeros((W, n))
        self._Y_shape = (n, p)
        self._z_shape = (n,)
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget all data and every event: back to ``theta_hat_0`` and ``theta_UB = vartheta_bar``."""
        self.resets: list[dict[str, float | int]] = []
        self._steps_total = 0
        self._rejected_increments = 0
        self._first_rejected_step: int | None = None
        self._rejected_samples = 0
        self._restart(self.theta_hat_0, self.vartheta_bar)

    def _restart(self, theta_start: NDArray[np.float64], theta_ub: float) -> None:
        """Forget the data (not the events): estimate ``theta_start``, certificate ``theta_ub``, no transport."""
        p = self.parameter_set.dim
        self._theta = np.asarray(theta_start, dtype=float).copy()
        self._transport_start = self._theta.copy()
        self._basis = np.eye(p)
        self._decay = np.ones(p)
        self._anchor = np.eye(p)
        self._steps_since_sample = 0
        self._floor = 0.0  # the floating-point part of theta_UB (its recursion from 0)
        self._phi_norm = 1.0  # prod of contractions >= ||Phi||
        self._theta_ub = float(theta_ub)
        self._start_bound = float(theta_ub)  # the certificate's value at its (re)start: the rounding terms scale with it
        self._lambda_min = 0.0
        self._S = np.zeros((p, p))
        self._r = np.zeros(p)
        self._residual_weight = 0.0  # sum_j ||Ycal_j||_F (sum_k ||z_k|| + theta_bar sum_k ||Y_k||_F)
        self._n_samples = 0
        self._n_updates = 0
        self._A = np.eye(p)
        self._c = np.zeros(p)
        self._contraction = 1.0
        self._floor_increment = 0.0
        self._Y_ring[:] = 0.0
        self._z_ring[:] = 0.0

    def transported_set(self) -> TransportedSet:
        """Where ``theta - theta_hat`` can be: ``Phi_k (Theta - theta_hat_0)`` plus the rounding allowance.

        The allowance is the floating-point part of ``theta_UB`` (same recursion) plus the rounding
        of ``Phi`` itself, ``8 p eps`` per step relative to ``||Phi|| <= prod of contractions``,
        times the certificate's start value (``vartheta_bar``, or after a restart the farthest distance it restarted at).
        """
        p = self.parameter_set.dim
        allowance = self._floor + 8 * p * _EPS * (self._steps_total + 1) * self._phi_norm * self._start_bound
        return TransportedSet(self._basis.copy(), self._decay.copy(), self._steps_since_sample, self._anchor.copy(),
                              self._transport_start.copy(), allowance)

    @property
    def theta_hat(self) -> NDArray[np.float64]:
        """Current estimate ``theta_hat``, shape ``(p,)`` (a copy)."""
        return self._theta.copy()

    @property
    def theta_ub(self) -> float:
        """Current certificate: ``||theta - theta_hat|| <= theta_ub`` for every ``theta`` in Theta consistent with the data."""
        return self._theta_ub

    @property
    def lambda_min(self) -> float:
        """``lambda_min(S)`` used by the certificate (a rounding-safe lower bound, non-decreasing)."""
        return self._lambda_min

    @property
    def n_samples(self) -> int:
        """Number of windowed samples taken so far (``N(t)``)."""
        return self._n_samples

    @property
    def rejected_increments(self) -> int:
        """Data increments refused by :meth:`update` because ``Y`` or ``z`` was not finite (skipped, never used)."""
        return self._rejected_increments

    @property
    def first_rejected_step(self) -> int | None:
        """Index (0-based, counting :meth:`update` calls since :meth:`reset`) of the first refused increment, or ``None``."""
        return self._first_rejected_step

    @property
    def rejected_samples(self) -> int:
        """Samples dropped because adding them would have made ``S``, ``r`` or the certificate overflow."""
        return self._rejected_samples

    @property
    def gram(self) -> NDArray[np.float64]:
        """``S = sum_j Ycal_j^T Ycal_j``, shape ``(p, p)`` (a copy)."""
        return self._S.copy()

    @property
    def moment(self) -> NDArray[np.float64]:
        """``r = sum_j Ycal_j^T Zcal_j``, shape ``(p,)`` (a copy)."""
        return self._r.copy()

    # ------------------------------------------------- compiled chunks' state
    def pack(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(theta_hat, scalars)``: copies of the estimator's estimate and scalar state, ``scalars`` in the order of
        :data:`~iclsafe.estimator._kernels.THETA_UB` ... ``REJECTED_SAMPLES``. The compiled chunk of steps and a sample
        advance them; :meth:`unpack` takes them back. The arrays of the window, the stack, the update and the
        transported set are shared, not copied (those two write them in place)."""
        scalars = np.empty(_KE.N_SCALARS)
        scalars[_KE.THETA_UB], scalars[_KE.FLOOR], scalars[_KE.PHI_NORM] = self._theta_ub, self._floor, self._phi_norm
        scalars[_KE.SINCE_SAMPLE], scalars[_KE.UPDATES] = self._steps_since_sample, self._n_updates
        scalars[_KE.STEPS_TOTAL], scalars[_KE.CONTRACTION] = self._steps_total, self._contraction
        scalars[_KE.FLOOR_INCREMENT], scalars[_KE.LAMBDA_MIN], scalars[_KE.GAIN] = self._floor_increment, self._lambda_min, self.gain
        scalars[_KE.RESIDUAL_WEIGHT], scalars[_KE.N_SAMPLES] = self._residual_weight, self._n_samples
        scalars[_KE.REJECTED_SAMPLES] = self._rejected_samples
        return self._theta.copy(), scalars

    def unpack(self, theta: NDArray[np.float64], scalars: NDArray[np.float64]) -> None:
        """The state :meth:`pack` gave, as a compiled chunk or a sample left it."""
        self._theta = theta
        self._theta_ub, self._floor = float(scalars[_KE.THETA_UB]), float(scalars[_KE.FLOOR])
        self._phi_norm, self._contraction = float(scalars[_KE.PHI_NORM]), float(scalars[_KE.CONTRACTION])
        self._floor_increment, self._lambda_min = float(scalars[_KE.FLOOR_INCREMENT]), float(scalars[_KE.LAMBDA_MIN])
        self.gain, self._residual_weight = float(scalars[_KE.GAIN]), float(scalars[_KE.RESIDUAL_WEIGHT])
        self._steps_since_sample, self._n_updates = int(scalars[_KE.SINCE_SAMPLE]), int(scalars[_KE.UPDATES])
        self._steps_total, self._n_samples = int(scalars[_KE.STEPS_TOTAL]), int(scalars[_KE.N_SAMPLES])
        self._rejected_samples = int(scalars[_KE.REJECTED_SAMPLES])

    # ----------------------------------------------------------------- update
    def update(self, Y: NDArray[np.float64], z: NDArray[np.float64]) -> UpdateEvent:
        """Advance one physics step.

        Propagates ``theta_hat`` and ``theta_UB`` over ``dt`` with the data known at the
        start of the step, then stores the increment and, when a window closes on the
        sampling grid, takes a sample (which acts from the next step on).

        A non-finite increment (any NaN or inf in ``Y`` or ``z``, or entries so large their
        squares overflow, which would make ``S`` infinite) is a fault: it is skipped (the
        window holds zeros for this step, and ``0 = 0 theta`` keeps the data equation of
        the window exact), counted in :attr:`rejected_increments`, and the step still
        advances ``theta_hat`` and ``theta_UB``. The estimate and the certificate therefore
        stay finite, and the certificate non-negative, whatever the data.

        Args:
            Y: Data increment ``Y_k``, shape ``(n, p)``.
            z: Data increment ``z_k``, shape ``(n,)``.

        Returns:
            What the step did: whether the increment was used, and the self-check's
            restart if there was one (also appended to :attr:`resets`).

        Raises:
            ConfigurationError: ``Y`` or ``z`` has the wrong shape (names both shapes).
        """
        if getattr(Y, "shape", None) != self._Y_shape or getattr(z, "shape", None) != self._z_shape:
            raise ConfigurationError(
                f"ICL data increment must have Y of shape {self._Y_shape} and z of shape {self._z_shape}, "
                f"got {getattr(Y, 'shape', type(Y).__name__)} and {getattr(z, 'shape', type(z).__name__)}"
            )
        accepted, residual, threshold, advanced, theta = _KE.check_and_advance(
            self._A, self._theta, self._c, Y, z, float(self._theta_ub), _KE.CheckSettings(self.self_check, self.data_tolerance, self._theta_bar, _EPS),
            self._Y_ring, self._z_ring, self._n_updates % self.window_steps,
        )
        event = _ACCEPTED if accepted else _REFUSED
        if not advanced:  # the self-check failed: restart, then the step from the restarted estimator
            event = self._fail_check(residual, threshold)
            slot = self._n_updates % self.window_steps
            theta = _KE.advance(self._A, self._theta, self._c, Y, z, accepted, self._Y_ring, self._z_ring, slot)
        self._theta = theta
        self._advance(accepted)
        return event

    def _advance(self, accepted: bool) -> None:
        """The scalar part of a step (certificate, counters) and, when a window closes on the grid, a sample."""
        self._theta_ub = self._contraction * self._theta_ub + self._floor_increment
        self._floor = self._contraction * self._floor + self._floor_increment
        self._phi_norm *= self._contraction
        self._steps_since_sample += 1
        if not accepted:
            if self._first_rejected_step is None:
                self._first_rejected_step = self._steps_total
            self._rejected_increments += 1
        self._n_updates += 1
        self._steps_total += 1
        k = self._n_updates - self.window_steps
        if k >= 0 and k % self.sample_steps == 0:
            self._sample()

    def _fail_check(self, residual: float, threshold: float) -> UpdateEvent:
        """The certificate is known false: record the event, restart from the projected estimate with the certificate
        ``Theta`` alone gives there (module docstring)."""
        self.resets.append({"step": self._steps_total, "residual": residual, "threshold": threshold})
        start = self.parameter_set.project(self._theta)
        self._restart(start, self.parameter_set.farthest_distance(start))
        return UpdateEvent(accepted=True, reset_residual=residual, reset_threshold=threshold)

    def _sample(self) -> None:
        """A sample of the window's integrals and the update it sets (:func:`~iclsafe.estimator._kernels.sample`, the
        compiled chunk of steps's own code; sums that overflow drop the sample and count it)."""
        theta, scalars = self.pack()
        _KE.sample(self._Y_ring, self._z_ring, self._S, self._r, self._A, self._c, self._basis, self._decay, self._anchor,
                   scalars, self._sample_settings())
        self.unpack(theta, scalars)

    def _sample_settings(self) -> _KE.SampleSettings:
        """The settings a sample needs (:class:`~iclsafe.estimator._kernels.SampleSettings`)."""
        return _KE.SampleSettings(0.0 if self.rate is None else self.rate, self.dt, MAX_GAIN_STEP, self.data_tolerance,
                                  self._theta_bar, self._start_bound)
