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
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import ConfigurationError, require
from ..parameters import ParameterSet

_EPS = float(np.finfo(float).eps)


def steps_in(duration: float, dt: float, name: str) -> int:
    """Number of physics steps in ``duration``; it must be a positive whole multiple of ``dt``."""
    require(
        isinstance(duration, (int, float)) and np.isfinite(duration) and duration > 0,
        f"{name} must be positive and finite, got {duration!r}",
    )
    n = int(round(duration / dt))
    require(
        n >= 1 and abs(n * dt - duration) <= 1e-9 * max(duration, dt),
        f"{name}={duration!r} s is not a whole number of physics steps of dt={dt!r} s "
        f"(nearest valid value: {max(n, 1) * dt!r} s)",
    )
    return n


def phi1(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """``(1 - exp(-x)) / x`` for ``x >= 0``, equal to 1 at ``x = 0``; stable for small ``x``."""
    return np.divide(-np.expm1(-x), x, out=np.ones_like(x), where=x > 1e-300)


def _phi1(x: float) -> float:
    """Scalar :func:`phi1`."""
    return -math.expm1(-x) / x if x > 1e-300 else 1.0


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
            ``k_CL = rate * N / lambda_max(S)``, i.e. the gain normalised by the mean excitation
            of one sample (``lambda_max(S) / N``). The best-excited direction then converges
            at ``rate * N`` [1/s] whatever the units and size of the data, so a 0.06 kg arm and a
            2 kg arm learn with the same setting. The gain is constant between samples, so the
            exact update and Lemma 1 hold as for a fixed gain.
        theta_hat_0: Initial estimate, shape ``(p,)``; must lie in ``parameter_set``.
        parameter_set: ``Theta`` of Assumption 1.
        vartheta_bar: Bound on ``||theta_1 - theta_2||`` over ``Theta``; the certificate
            starts here. Defaults to the diameter of ``parameter_set``.
        data_tolerance: Relative accuracy ``eps`` of each data increment:
            ``||z_k - Y_k theta|| <= eps (||z_k|| + theta_bar ||Y_k||_F)``. Round-off of the
            simulator is ~1e-16; 0 leaves only the rounding terms, so ``theta_UB``
            then equals eq. 10 to within a few ulps until it nears the round-off floor.
        theta_names: Names of the parameters, for messages and recordings.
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
    ) -> None:
        require(
            isinstance(dt, (int, float)) and np.isfinite(dt) and dt > 0,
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
                value is None or (isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value) and value > 0),
                f"{name} must be positive and finite, got {value!r}",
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
            isinstance(vartheta_bar, (int, float)) and np.isfinite(vartheta_bar) and vartheta_bar > 0,
            f"vartheta_bar must be positive and finite, got {vartheta_bar!r}",
        )
        require(
            isinstance(data_tolerance, (int, float)) and np.isfinite(data_tolerance) and data_tolerance >= 0,
            f"data_tolerance must be >= 0 and finite, got {data_tolerance!r}",
        )
        require(int(n_equations) >= 1, f"n_equations must be >= 1, got {n_equations!r}")
        names = tuple(theta_names) if theta_names is not None else tuple(f"theta_{j}" for j in range(p))
        require(len(names) == p, f"theta_names has {len(names)} names for {p} parameters")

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
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget all data: back to ``theta_hat_0`` and ``theta_UB = vartheta_bar``."""
        p = self.parameter_set.dim
        self._theta = self.theta_hat_0.copy()
        self._theta_ub = self.vartheta_bar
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
    def gram(self) -> NDArray[np.float64]:
        """``S = sum_j Ycal_j^T Ycal_j``, shape ``(p, p)`` (a copy)."""
        return self._S.copy()

    @property
    def moment(self) -> NDArray[np.float64]:
        """``r = sum_j Ycal_j^T Zcal_j``, shape ``(p,)`` (a copy)."""
        return self._r.copy()

    # ----------------------------------------------------------------- update
    def update(self, Y: NDArray[np.float64], z: NDArray[np.float64]) -> None:
        """Advance one physics step.

        Propagates ``theta_hat`` and ``theta_UB`` over ``dt`` with the data known at the
        start of the step, then stores the increment and, when a window closes on the
        sampling grid, takes a sample (which acts from the next step on).

        Args:
            Y: Data increment ``Y_k``, shape ``(n, p)``.
            z: Data increment ``z_k``, shape ``(n,)``.
        """
        self._theta = self._A @ self._theta + self._c
        self._theta_ub = self._contraction * self._theta_ub + self._floor_increment
        slot = self._n_updates % self.window_steps
        self._Y_ring[slot] = Y
        self._z_ring[slot] = z
        self._n_updates += 1
        k = self._n_updates - self.window_steps
        if k >= 0 and k % self.sample_steps == 0:
            self._sample()

    def _sample(self) -> None:
        Ycal = self._Y_ring.sum(axis=0)
        zcal = self._z_ring.sum(axis=0)
        self._S += Ycal.T @ Ycal
        self._r += Ycal.T @ zcal
        self._n_samples += 1
        size_z = float(np.sqrt(np.einsum("ij,ij->i", self._z_ring, self._z_ring)).sum())
        size_Y = float(np.sqrt(np.einsum("ijk,ijk->i", self._Y_ring, self._Y_ring)).sum())
        self._residual_weight += math.sqrt(float(np.vdot(Ycal, Ycal))) * (size_z + self._theta_bar * size_Y)
        self._refresh_transition()

    def _refresh_transition(self) -> None:
        p = self.parameter_set.dim
        l, V = np.linalg.eigh(self._S)
        l_max = max(float(l[-1]), 0.0)
        # Rounding-safe lower bound on lambda_min(S); S only accumulates, so the true
        # lambda_min never decreases and the previous bound stays valid.
        lam = max(float(l[0]) - 8 * p * _EPS * l_max, self._lambda_min, 0.0)
        self._lambda_min = lam
        if self.rate is not None:
            self.gain = self.rate * self._n_samples / l_max if l_max > 0.0 else 0.0
        kh = self.gain * self.dt
        lp = np.maximum(l, 0.0)
        weights = kh * phi1(kh * lp)
        self._A = (V * np.exp(-kh * lp)) @ V.T
        self._c = (V * weights) @ (V.T @ self._r)
        self._contraction = math.exp(-kh * lam)
        # Floating-point terms of the certificate (see module docstring).
        rel = self.data_tolerance + 4 * (self.window_steps + p + self._n_samples) * _EPS
        residual = rel * self._residual_weight + 8 * p * _EPS * l_max * self._theta_bar
        w_max = kh * _phi1(kh * lam)
        arithmetic = 8 * p * _EPS * (self._theta_bar + self.vartheta_bar + math.sqrt(float(self._c @ self._c)))
        self._floor_increment = w_max * residual + arithmetic
