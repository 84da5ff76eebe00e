"""Whether some input meets every barrier's discrete target under MuJoCo's own step.

An oracle for tests and benchmarks that shares no code with the constraint rows: it knows only
the barrier functions, their coordinates (MuJoCo's kinematics), their lifting gains and class-K
functions, and steps MuJoCo itself. At a state ``(q, v)``, with ``h_i`` the barrier values,

    psi_i  = (h_i(q) - h_i(q - dt v)) / dt + lambda h_i(q)              (now)
    T_i    = min(psi_i - dt gamma(psi_i) [capped at 0 where psi_i <= 0], -h_i(q) / dt)
    psi_i' = (h_i(q') - h_i(q)) / dt + lambda h_i(q'),   q' = MuJoCo's step from (q, v) under u,

an input ``u`` *meets the targets* when ``T_i - psi_i'(u) >= 0`` for every barrier (and, with
several models, for every model: e.g. the corners of a parameter set). These are the targets the
discrete-step rows promise (:mod:`iclsafe.dynamics.euler_lagrange_rows`): a step the safety filter
calls infeasible at a state where the oracle finds such an input is a *false infeasibility*, a
bound looser than the physics.

The search: MuJoCo's next configuration is affine in ``u`` (motors, no clamping inside the box),
so ``psi_i'(u)`` is nearly affine; the oracle takes its slope by differences of real steps, solves
the linear program ``max_u min_i`` margin on the box (SciPy's HiGHS), steps MuJoCo at the answer to
measure the true margins, and repeats from there a few times. The answer is always a measured
margin of a real step.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from .barriers import BarrierSet
from .exceptions import ConfigurationError


@dataclass(frozen=True)
class Feasibility:
    """What the oracle found at one state.

    Attributes:
        feasible: Some input of the box meets every target under every model (``margin >= 0``).
        margin: The best ``min_i (T_i - psi_i'(u))`` found (worst over the models), measured on MuJoCo's step.
        u: The input that gave it, shape ``(m,)``.
        margins: ``T_i - psi_i'(u)`` per barrier at ``u`` (worst over the models), shape ``(d,)``.
        target: ``T_i``, shape ``(d,)``.
    """

    feasible: bool
    margin: float
    u: NDArray[np.float64]
    margins: NDArray[np.float64]
    target: NDArray[np.float64]


class FeasibilityOracle:
    """Searches the actuator box for an input that meets every barrier's discrete target (module doc).

    Args:
        models: The true model, or several (the input must work for each); all of one structure.
        barrier_sets: The barriers, with coordinates (bound here to the models).
        u_lower, u_upper: The input box, shape ``(m,)``; an unlimited input is searched within
            ``1e3 (1 + |u_start|)`` of the start.
        iterations: Linear programs solved per check.
    """

    def __init__(
        self,
        models: Sequence[mujoco.MjModel],
        barrier_sets: Sequence[BarrierSet],
        u_lower: NDArray[np.float64],
        u_upper: NDArray[np.float64],
        *,
        iterations: int = 6,
    ) -> None:
        if not models:
            raise ConfigurationError("the feasibility oracle needs at least one model")
        for bset in barrier_sets:
            if bset.coordinates is None:
                raise ConfigurationError(f"barrier set {list(bset.names)} has no coordinates")
            bset.coordinates.bind(models[0])
        self.models = list(models)
        self.data = [mujoco.MjData(m) for m in self.models]
        self.barrier_sets = tuple(barrier_sets)
        self.lower = np.asarray(u_lower, dtype=float)
        self.upper = np.asarray(u_upper, dtype=float)
        self.dt = float(self.models[0].opt.timestep)
        self.iterations = int(iterations)
        self.lift = np.array([s.lift_gain for s in self.barrier_sets for _ in s.barriers])

    # ------------------------------------------------------------- barriers
    def _values(self, model: mujoco.MjModel, data: mujoco.MjData) -> NDArray[np.float64]:
        """Every barrier at ``data.qpos`` (kinematics recomputed), margins of the sets included."""
        mujoco.mj_kinematics(model, data)
        out: list[float] = []
        for bset in self.barrier_sets:
            y = np.array(bset.coordinates.position(model, data), dtype=float)  # type: ignore[union-attr]
            out.extend(float(b.value(y)) + bset.margin for b in bset.barriers)
        return np.array(out)

    def targets(self, q: NDArray[np.float64], v: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``(h, psi, T)`` at the state ``(q, v)`` (module doc)."""
        model, data = self.models[0], self.data[0]
        dt = self.dt
        data.qpos[:] = q
        h = self._values(model, data)
        data.qpos[:] = q - dt * v
        h_prev = self._values(model, data)
        psi = (h - h_prev) / dt + self.lift * h
        gamma = np.concatenate([np.asarray(s.gamma(psi[i : i + len(s)]), dtype=float) for i, s in self._offsets()])
        target = psi - dt * gamma
        target = np.where(psi <= 0.0, np.minimum(target, 0.0), target)
        with np.errstate(invalid="ignore"):
            target = np.minimum(target, -h / dt)
        return h, psi, target

    def _offsets(self) -> list[tuple[int, BarrierSet]]:
        out: list[tuple[int, BarrierSet]] = []
        i = 0
        for s in self.barrier_sets:
            out.append((i, s))
            i += len(s)
        return out

    def margins(self, q: NDArray[np.float64], v: NDArray[np.float64], u: NDArray[np.float64], target: NDArray[np.float64], h: NDArray[np.float64]) -> NDArray[np.float64]:
        """``T_i - psi_i'(u)`` per model and barrier, shape ``(n_models, d)``: one MuJoCo step per model."""
        out = []
        for model, data in zip(self.models, self.data):
            mujoco.mj_resetData(model, data)
            data.qpos[:], data.qvel[:], data.ctrl[:] = q, v, u
            mujoco.mj_step(model, data)
            h1 = self._values(model, data)
            psi1 = (h1 - h) / self.dt + self.lift * h1
            out.append(target - psi1)
        return np.array(out)

    # --------------------------------------------------------------- search
    def check(self, q: NDArray[np.float64], v: NDArray[np.float64], start: NDArray[np.float64] | None = None) -> Feasibility:
        """Search for an input meeting every target at ``(q, v)``, from ``start`` (default the box centre)."""
        from scipy.optimize import linprog

        q, v = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
        h, _, target = self.targets(q, v)
        finite = np.isfinite(self.lower) & np.isfinite(self.upper)
        centre = np.zeros(self.lower.shape)
        centre[finite] = 0.5 * (self.lower[finite] + self.upper[finite])  # (an input without limits starts at 0)
        u = np.clip(centre if start is None else np.asarray(start, dtype=float), self.lower, self.upper)
        lo = np.where(np.isfinite(self.lower), self.lower, u - 1e3 * (1.0 + np.abs(u)))
        hi = np.where(np.isfinite(self.upper), self.upper, u + 1e3 * (1.0 + np.abs(u)))
        m = u.size
        best_u, best = u, np.full((len(self.models), target.size), -np.inf)
        for iteration in range(self.iterations + 1):
            base = self.margins(q, v, u, target, h)
            if base.min() > best.min():
                best_u, best = u, base
            if best.min() >= 0.0 or iteration == self.iterations:
                break
            # slope of every margin along each input, by differences of real steps
            step = 1e-3 * np.maximum(hi - lo, 1e-9)
            slopes = np.empty((m,) + base.shape)
            for j in range(m):
                probe = u.copy()
                probe[j] = u[j] + step[j] if u[j] + step[j] <= hi[j] else u[j] - step[j]
                slopes[j] = (self.margins(q, v, probe, target, h) - base) / (probe[j] - u[j])
            # max t  s.t.  base + slopes^T (x - u) >= t,  lo <= x <= hi   (variables x, t)
            A = slopes.reshape(m, -1).T  # (n_models * d, m)
            A_ub = np.hstack([-A, np.ones((A.shape[0], 1))])
            b_ub = base.reshape(-1) - A @ u
            result = linprog(np.r_[np.zeros(m), -1.0], A_ub=A_ub, b_ub=b_ub, bounds=[*zip(lo, hi), (None, None)], method="highs")
            if result.status != 0:
                break
            u_next = np.clip(result.x[:m], lo, hi)
            if np.allclose(u_next, u, rtol=0.0, atol=1e-12 * (1.0 + float(np.abs(u).max()))):
                break
            u = u_next
        worst = best.min(axis=0)
        return Feasibility(feasible=bool(worst.min() >= 0.0), margin=float(worst.min()), u=best_u.copy(), margins=worst, target=target)
