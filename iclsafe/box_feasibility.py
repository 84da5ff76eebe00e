r"""Whether ONE input meets every barrier's discrete target under MuJoCo's step for a whole parameter box at once.

The box oracle of issue 27: :class:`~iclsafe.feasibility.FeasibilityOracle` (the search with real MuJoCo steps and
HiGHS linear programs) run over many compiled models at once, one per parameter vector of a box. Like that oracle it
shares no code with the constraint rows (:mod:`iclsafe.dynamics`'s ``*rows*`` modules): it knows the barriers, their
coordinates and gains, writes parameters into MuJoCo models and steps them. At a state ``(q, v)`` with the targets
``T_i`` of :mod:`iclsafe.feasibility`, an input ``u`` of the actuator box *meets the box* when

.. math::  \min_{k}\ \min_i\ \big(T_i - \psi_i'(u;\ \theta_k)\big) \ \ge\ 0,

``psi_i'(u; theta_k)`` read after MuJoCo's own step (``mj_step``) of the model written with ``theta_k``, for every
``theta_k`` of the checked set. For a sub-box ``[lower, upper]`` of ``Theta`` that set is

- **total-mass form** (``theta = [s, d_1..d_k]``: total mass [kg], dampings of the uncertain joints [N m s/rad or
  N s/m]): the ``2^p`` vertices of the sub-box (fewer where ``lower_j = upper_j``), ``samples`` points inside it
  (fixed unit draws ``lower + r (upper - lower)``, ``r ~ U[0, 1]^p``, so a shrinking box keeps the same relative
  points) and the truth. A model is written as the plant writes its truth
  (:meth:`~iclsafe.plants.MujocoPlant.set_true_parameter`): from the pristine truth model's ``body_mass`` and
  ``body_inertia``, ``mj_setTotalmass(s)`` (every body scaled by ``s / s_0``), the dampings set, ``mj_setConst``;
- **payload form** (``theta = [pi, d]``, ``pi`` the ten inertial parameters of one body, ``"full"``: see
  :mod:`iclsafe.dynamics.body_inertia`; :class:`PayloadSet`): ``Theta``'s box holds parameters no body has, so the
  points are physically consistent payloads: point masses at the 8 corners of the centre-of-mass box at the least
  and the most payload mass (one point for a zero mass), the consistent set's extreme points among payloads with
  no rotational inertia of their own (moments up to ``max_moment`` appear only among the samples), times the
  damping vertices; ``samples`` random consistent payloads (mass, centre uniform in
  their ranges, principal moments uniform in ``[0, max_moment]`` obeying the triangle inequalities, a random
  orientation) with random dampings; and the truth. For a sub-box, the payload's mass range and centre box implied
  by the sub-box's ``m`` and ``h = m c`` ranges are used, and only the payloads whose ten parameters lie in the
  sub-box are kept (so on a narrowed box the set may miss extreme points of ``sub-box ∩ consistent``: the oracle is
  then optimistic). Written with :func:`~iclsafe.dynamics.set_body_parameters` (the checked setter).

Models are compiled once per slot (a deep copy of the truth) and rewritten only when a slot's parameters change: the
vertices of ``Theta`` cost nothing after the first check; on icl's shrinking boxes a rewrite is a few array copies
and ``mj_setConst`` per model.

Neither sampling nor vertices make this an exact test of "every theta of the box" (the total mass enters
non-linearly, and a payload box holds inconsistent parameters); they make it a measured one, with the worst
model named.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from itertools import product
from pathlib import Path
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import mjcf
from .barriers import BarrierSet
from .exceptions import ConfigurationError
from .dynamics.rigid_body import PayloadSet
from .feasibility import FeasibilityOracle

if TYPE_CHECKING:
    from .scenarios import Scenario


@dataclass(frozen=True)
class BoxFeasibility:
    """What the box oracle found at one state.

    Attributes:
        feasible: One input of the actuator box meets every target under every checked model (``margin >= 0``).
        margin: ``min_k min_i (T_i - psi_i'(u; theta_k))`` at ``u``, measured on MuJoCo's step (units of ``psi``).
        u: The input found, shape ``(m,)``.
        margins: ``T_i - psi_i'(u; theta_k)`` per model and barrier, shape ``(n_models, d)``.
        target: ``T_i``, shape ``(d,)``.
        thetas: The parameters of each checked model, shape ``(n_models, p)``.
        labels: What each model is (``"vertex 0101"``, ``"payload corner ..."``, ``"sample 2"``, ``"truth"``).
        worst: The index of the model with the least margin at ``u``.
    """

    feasible: bool
    margin: float
    u: NDArray[np.float64]
    margins: NDArray[np.float64]
    target: NDArray[np.float64]
    thetas: NDArray[np.float64]
    labels: tuple[str, ...]
    worst: int

    @property
    def worst_theta(self) -> NDArray[np.float64]:
        """The parameters of the worst model, shape ``(p,)``."""
        return self.thetas[self.worst].copy()

    @property
    def worst_label(self) -> str:
        """What the worst model is."""
        return self.labels[self.worst]


class BoxFeasibilityOracle:
    """One input for every model of a parameter box at once, searched with MuJoCo's step (module doc).

    Args:
        model: The truth: a compiled model (copied, never changed) or an MJCF path.
        uncertain_joints: The joints whose dampings are the last parameters, in order.
        barrier_sets: The barriers, with coordinates.
        u_lower, u_upper: The actuator box, shape ``(m,)`` each (``+-inf`` where unlimited).
        theta_lower, theta_upper: ``Theta``, shape ``(p,)`` each; ``p = 1 + k`` (total-mass form) or ``10 + k``
            (payload form).
        payload: The payload form's consistent set (:class:`PayloadSet`); ``None``: the total-mass form.
        truth: The true parameters, shape ``(p,)`` (the model as given is their model); ``None``: read from the
            model (total-mass form) or not checked (payload form).
        samples: Random points inside the box, besides its vertices and the truth.
        seed: Seed of those points.
        iterations: Linear programs per check (:class:`~iclsafe.feasibility.FeasibilityOracle`).

    Raises:
        ConfigurationError: Bounds of the wrong shape, not finite or reversed, a negative ``samples``, or a payload
            set that does not fit ``theta``.
        ModelError: A joint, body or coordinate the model does not have.
    """

    def __init__(
        self,
        model: mujoco.MjModel | str | Path,
        uncertain_joints: Sequence[str],
        barrier_sets: Sequence[BarrierSet],
        u_lower: ArrayLike,
        u_upper: ArrayLike,
        theta_lower: ArrayLike,
        theta_upper: ArrayLike,
        *,
        payload: PayloadSet | None = None,
        truth: ArrayLike | None = None,
        samples: int = 4,
        seed: int = 0,
        iterations: int = 6,
    ) -> None:
        pristine = copy.deepcopy(model) if isinstance(model, mujoco.MjModel) else mjcf.load_model(model)
        self.pristine = pristine
        self.uncertain_joints = tuple([uncertain_joints] if isinstance(uncertain_joints, str) else uncertain_joints)
        self._dofs = mjcf.uncertain_dofs(pristine, self.uncertain_joints)
        self.barrier_sets = tuple(barrier_sets)
        self.u_lower = np.asarray(u_lower, dtype=float)
        self.u_upper = np.asarray(u_upper, dtype=float)
        if self.u_lower.shape != (pristine.nu,) or self.u_upper.shape != (pristine.nu,):
            raise ConfigurationError(f"u_lower and u_upper must have shape ({pristine.nu},), got {self.u_lower.shape} and {self.u_upper.shape}")
        self.payload = payload
        k = len(self.uncertain_joints)
        p = (10 if payload is not None else 1) + k
        self.lower, self.upper = self._box(theta_lower, theta_upper, p, "Theta")
        if payload is not None:
            own = np.asarray(payload.own, dtype=float)
            lo_m, hi_m = (float(x) for x in payload.mass)
            if own.shape != (10,) or not (0.0 <= lo_m <= hi_m < np.inf) or not np.less_equal(payload.com_lower, payload.com_upper).all():
                raise ConfigurationError(f"payload set {payload!r}: need own of shape (10,), 0 <= mass lo <= hi < inf, com_lower <= com_upper")
            from .dynamics.body_inertia import body_parameters  # (here: the module loads on checkouts without it)

            body_parameters(pristine, payload.body)  # (a body the model has, else ModelError)
        if samples < 0:
            raise ConfigurationError(f"samples must be >= 0, got {samples!r}")
        self.samples = int(samples)
        self.iterations = int(iterations)
        rng = np.random.default_rng(seed)
        self._unit = rng.uniform(0.0, 1.0, (self.samples, p))  # total-mass samples, relative to the box
        self._payload_draws = rng.uniform(0.0, 1.0, (self.samples, 10 + k))  # payload samples: m, c, moments, rotation, d
        if truth is None and payload is None:
            truth = mjcf.true_parameters(pristine, self.uncertain_joints)
        self.truth = None if truth is None else np.asarray(truth, dtype=float)
        if self.truth is not None and self.truth.shape != (p,):
            raise ConfigurationError(f"truth must have shape ({p},), got {self.truth.shape}")
        self._slots: list[mujoco.MjModel] = []
        self._written: list[NDArray[np.float64] | None] = []
        self._scratch = mujoco.MjData(pristine)
        self._oracles: dict[int, FeasibilityOracle] = {}

    # ------------------------------------------------------------- building
    @classmethod
    def from_scenario(cls, scenario: Scenario, *, samples: int = 4, seed: int = 0, iterations: int = 6) -> BoxFeasibilityOracle:
        """The box oracle of a MuJoCo scenario: its truth model, uncertain joints, barriers, input box and ``Theta``
        (a :class:`~iclsafe.parameters.Box`); the payload form when the plant declares one ``"full"`` body (the
        scenario's ``payload_*`` settings and the dynamics' ``inertia_floor`` as the body without payload).

        Raises:
            ConfigurationError: Not a MuJoCo scenario, ``Theta`` not a box, or a body form other than one payload.
        """
        from .parameters import Box

        loop = scenario.loop
        plant = loop.plant
        if not hasattr(plant, "uncertain_joints") or not hasattr(plant, "model"):
            raise ConfigurationError(f"the box oracle needs a MuJoCo plant, got {type(plant).__name__}")
        theta_set = loop.safety_filter.parameter_set
        if not isinstance(theta_set, Box):
            raise ConfigurationError(f"the box oracle needs Theta to be a Box, got {type(theta_set).__name__}")
        payload = None
        bodies: Mapping[str, str] = getattr(plant, "uncertain_bodies", {}) or {}
        if bodies:
            settings: dict[str, Any] = scenario.parameters
            floor = getattr(loop.dynamics, "inertia_floor", None)
            if list(bodies.values()) != ["full"] or floor is None or "payload_mass_range" not in settings:
                raise ConfigurationError(
                    f"the box oracle knows the total-mass form and one 'full' payload body with payload_* settings; got {dict(bodies)}"
                )
            body = next(iter(bodies))
            payload = PayloadSet(
                body=body, own=np.asarray(floor, dtype=float)[:10].copy(), mass=tuple(settings["payload_mass_range"]),  # type: ignore[arg-type]
                com_lower=tuple(settings["payload_com_lower"]), com_upper=tuple(settings["payload_com_upper"]),  # type: ignore[arg-type]
                max_moment=float(settings.get("payload_max_moment", 0.0)),
            )
        return cls(
            plant.model, plant.uncertain_joints, loop.barrier_sets, loop.dynamics.u_lower, loop.dynamics.u_upper,
            theta_set.lower, theta_set.upper, payload=payload, truth=plant.true_theta(), samples=samples, seed=seed,
            iterations=iterations,
        )

    @staticmethod
    def _box(lower: ArrayLike, upper: ArrayLike, p: int, name: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        lo, hi = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
        if lo.shape != (p,) or hi.shape != (p,) or not np.isfinite([*lo, *hi]).all() or not (lo <= hi).all():
            raise ConfigurationError(f"{name} must be two finite vectors of shape ({p},) with lower <= upper, got {lo.tolist()} and {hi.tolist()}")
        return lo, hi

    def _sub_box(self, lower: ArrayLike | None, upper: ArrayLike | None) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``[lower, upper]`` (default ``Theta``), checked to lie in ``Theta`` (to ``1e-12`` of its widths)."""
        lo, hi = self._box(self.lower if lower is None else lower, self.upper if upper is None else upper, self.lower.size, "the box")
        slack = 1e-12 * (1.0 + np.abs(self.lower) + np.abs(self.upper))
        if (lo < self.lower - slack).any() or (hi > self.upper + slack).any():
            raise ConfigurationError(f"the box [{lo.tolist()}, {hi.tolist()}] is not inside Theta [{self.lower.tolist()}, {self.upper.tolist()}]")
        return np.maximum(lo, self.lower), np.minimum(hi, self.upper)

    # ------------------------------------------------------------ the points
    def parameters(self, lower: ArrayLike | None = None, upper: ArrayLike | None = None) -> tuple[NDArray[np.float64], tuple[str, ...]]:
        """The parameters checked for the box ``[lower, upper]`` (default ``Theta``) and their labels (module doc),
        shape ``(n_models, p)``."""
        lo, hi = self._sub_box(lower, upper)
        if self.payload is None:
            points, labels = self._mass_points(lo, hi)
        else:
            points, labels = self._payload_points(lo, hi)
        # a degenerate box repeats points (its samples are its vertices): each point once, the truth last
        truth_key = None if self.truth is None else tuple(self.truth.tolist())
        unique: dict[tuple[float, ...], str] = {}
        for theta, label in zip(points, labels):
            if tuple(theta.tolist()) != truth_key:
                unique.setdefault(tuple(theta.tolist()), label)
        points, labels = [np.array(key) for key in unique], list(unique.values())
        if self.truth is not None:
            points.append(self.truth.copy())
            labels.append("truth")
        return np.array(points), tuple(labels)

    def _mass_points(self, lo: NDArray[np.float64], hi: NDArray[np.float64]) -> tuple[list[NDArray[np.float64]], list[str]]:
        points = [theta for theta, _ in _vertices(lo, hi)]
        labels = [f"vertex {bits}" for _, bits in _vertices(lo, hi)]
        for i, r in enumerate(self._unit):
            points.append(lo + r * (hi - lo))
            labels.append(f"sample {i}")
        return points, labels

    def _payload_points(self, lo: NDArray[np.float64], hi: NDArray[np.float64]) -> tuple[list[NDArray[np.float64]], list[str]]:
        """Consistent payloads inside ``[lo, hi]`` times the damping vertices, then random consistent ones (module doc)."""
        points: list[NDArray[np.float64]] = []
        labels: list[str] = []
        for pi, name in self._payload_corners(lo, hi):
            for d, bits in _vertices(lo[10:], hi[10:]):
                points.append(np.concatenate([pi, d]))
                labels.append(f"payload {name}, dampings {bits}")
        for i, theta in self._payload_samples(lo, hi):
            points.append(theta)
            labels.append(f"sample {i}")
        return points, labels

    def _payload_masses(self, lo: NDArray[np.float64], hi: NDArray[np.float64]) -> tuple[float, float]:
        """The payload masses the sub-box allows, ``[max(m_lo, lo_0 - own_0), min(m_hi, hi_0 - own_0)]`` [kg] (empty
        when the first exceeds the second)."""
        assert self.payload is not None
        own = self.payload.own
        return max(float(self.payload.mass[0]), float(lo[0] - own[0])), min(float(self.payload.mass[1]), float(hi[0] - own[0]))

    def _inside(self, pi: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64]) -> bool:
        """Whether a body's ten parameters lie in the sub-box's first ten ranges (to ``1e-9`` of their size)."""
        slack = 1e-9 * (1.0 + np.abs(lo[:10]) + np.abs(hi[:10]))
        return bool(((pi >= lo[:10] - slack) & (pi <= hi[:10] + slack)).all())

    def _payload_corners(self, lo: NDArray[np.float64], hi: NDArray[np.float64]) -> list[tuple[NDArray[np.float64], str]]:
        """Point masses at the corners of the centre box at the least and the most payload mass the sub-box allows.

        At a payload mass ``m > 0`` the centre lies in ``[(lo_h - own_h) / m, (hi_h - own_h) / m] ∩ [com_lower,
        com_upper]`` (``h = m c``, entries 1-3); a zero mass is the bare body. Only bodies inside the sub-box are kept.
        """
        assert self.payload is not None
        own = np.asarray(self.payload.own, dtype=float)
        m_lo, m_hi = self._payload_masses(lo, hi)
        bodies: list[tuple[NDArray[np.float64], str]] = []
        for m in sorted({m_lo, m_hi}) if m_lo <= m_hi else []:
            if m <= 0.0:
                bodies += [(own.copy(), "none")] if self._inside(own, lo, hi) else []
                continue
            c_lo = np.maximum(np.asarray(self.payload.com_lower, dtype=float), (lo[1:4] - own[1:4]) / m)
            c_hi = np.minimum(np.asarray(self.payload.com_upper, dtype=float), (hi[1:4] - own[1:4]) / m)
            for c, _ in _vertices(c_lo, c_hi) if (c_lo <= c_hi).all() else []:
                pi = own + payload_pi(m, c, np.zeros((3, 3)))
                bodies += [(pi, f"{m:g} kg at {np.round(c, 4).tolist()}")] if self._inside(pi, lo, hi) else []
        return bodies

    def _payload_samples(self, lo: NDArray[np.float64], hi: NDArray[np.float64]) -> list[tuple[int, NDArray[np.float64]]]:
        """Random consistent payloads in the sub-box (mass and centre uniform, moments obeying the triangle
        inequalities, a random orientation) with uniform dampings: the ones inside it, numbered by draw."""
        assert self.payload is not None
        pay = self.payload
        m_lo, m_hi = self._payload_masses(lo, hi)
        c_lo, c_hi = np.asarray(pay.com_lower, dtype=float), np.asarray(pay.com_upper, dtype=float)
        out: list[tuple[int, NDArray[np.float64]]] = []
        for i, r in enumerate(self._payload_draws if m_lo <= m_hi else []):
            m = m_lo + r[0] * (m_hi - m_lo)
            frame = _rotation(r[7:10])
            pi = np.asarray(pay.own, dtype=float) + payload_pi(m, c_lo + r[1:4] * (c_hi - c_lo), frame @ np.diag(_triangle_moments(r[4:7], pay.max_moment)) @ frame.T)
            if m > 0.0 and self._inside(pi, lo, hi):
                out.append((i, np.concatenate([pi, lo[10:] + r[10:] * (hi[10:] - lo[10:])])))
        return out

    # ------------------------------------------------------------- writing
    def _write(self, model: mujoco.MjModel, theta: NDArray[np.float64]) -> None:
        """Write ``theta`` into ``model`` (a copy of the pristine truth) as the plant writes its truth (module doc)."""
        self._restore(model)
        if self.payload is None:
            mujoco.mj_setTotalmass(model, float(theta[0]))
            model.dof_damping[self._dofs] = theta[1:]
        else:
            from .dynamics.body_inertia import set_body_parameters

            set_body_parameters(model, self.payload.body, theta[:10])
            model.dof_damping[self._dofs] = theta[10:]
        mujoco.mj_setConst(model, self._scratch)

    def _restore(self, model: mujoco.MjModel) -> None:
        """The pristine truth's masses, inertias, inertial frames and dampings, copied into ``model``."""
        pristine = self.pristine
        model.body_mass[:] = pristine.body_mass
        model.body_inertia[:] = pristine.body_inertia
        model.body_ipos[:] = pristine.body_ipos
        model.body_iquat[:] = pristine.body_iquat
        model.dof_damping[:] = pristine.dof_damping

    def models(self, thetas: NDArray[np.float64], labels: Sequence[str]) -> list[mujoco.MjModel]:
        """One compiled model per row of ``thetas``, shape ``(n_models, p)``: slots reused, a slot rewritten only when
        its parameters change; ``"truth"`` is the model as given (its arrays copied back if the slot held another)."""
        out: list[mujoco.MjModel] = []
        for i, (theta, label) in enumerate(zip(thetas, labels)):
            while len(self._slots) <= i:
                self._slots.append(copy.deepcopy(self.pristine))
                self._written.append(None)  # None: the slot is the model as given
            slot, written = self._slots[i], self._written[i]
            if label == "truth":
                if written is not None:
                    self._restore(slot)
                    mujoco.mj_setConst(slot, self._scratch)
                    self._written[i] = None
            elif written is None or not np.array_equal(written, theta):
                self._write(slot, theta)
                self._written[i] = theta.copy()
            out.append(slot)
        return out

    def _oracle(self, models: list[mujoco.MjModel]) -> FeasibilityOracle:
        n = len(models)
        oracle = self._oracles.get(n)
        if oracle is None or any(a is not b for a, b in zip(oracle.models, models)):
            oracle = FeasibilityOracle(models, self.barrier_sets, self.u_lower, self.u_upper, iterations=self.iterations)
            self._oracles[n] = oracle
        return oracle

    # --------------------------------------------------------------- checks
    def check(
        self, q: ArrayLike, v: ArrayLike, lower: ArrayLike | None = None, upper: ArrayLike | None = None,
        *, start: ArrayLike | None = None,
    ) -> BoxFeasibility:
        """Search the actuator box for one input meeting every target for every model of ``[lower, upper]``
        (default ``Theta``) at the state ``(q, v)`` (shapes ``(nq,)``, ``(nv,)``), from ``start`` (default the box
        centre).

        Raises:
            ConfigurationError: A state of the wrong shape or not finite, or a box not inside ``Theta``.
        """
        q_arr, v_arr = self._state(q, v)
        thetas, labels = self.parameters(lower, upper)
        oracle = self._oracle(self.models(thetas, labels))
        found = oracle.check(q_arr, v_arr, None if start is None else np.asarray(start, dtype=float))
        h, _, target = oracle.targets(q_arr, v_arr)
        margins = oracle.margins(q_arr, v_arr, found.u, target, h)
        worst = int(np.argmin(margins.min(axis=1)))
        margin = float(margins.min())
        return BoxFeasibility(
            feasible=margin >= 0.0, margin=margin, u=found.u.copy(), margins=margins, target=target,
            thetas=thetas, labels=labels, worst=worst,
        )

    def step_margins(
        self, q: ArrayLike, v: ArrayLike, u: ArrayLike, lower: ArrayLike | None = None, upper: ArrayLike | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], tuple[str, ...]]:
        """``(margins, target, thetas, labels)`` under the input ``u`` (no search): ``T_i - psi_i'(u; theta_k)`` per
        model and barrier, shape ``(n_models, d)``, one MuJoCo step per model."""
        q_arr, v_arr = self._state(q, v)
        thetas, labels = self.parameters(lower, upper)
        oracle = self._oracle(self.models(thetas, labels))
        h, _, target = oracle.targets(q_arr, v_arr)
        u_arr = np.asarray(u, dtype=float)
        if u_arr.shape != self.u_lower.shape or not np.isfinite(u_arr).all():
            raise ConfigurationError(f"u must be finite with shape {self.u_lower.shape}, got {u_arr.tolist()}")
        return oracle.margins(q_arr, v_arr, u_arr, target, h), target, thetas, labels

    def _state(self, q: ArrayLike, v: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        q_arr, v_arr = np.asarray(q, dtype=float), np.asarray(v, dtype=float)
        if q_arr.shape != (self.pristine.nq,) or v_arr.shape != (self.pristine.nv,) or not (np.isfinite(q_arr).all() and np.isfinite(v_arr).all()):
            raise ConfigurationError(
                f"the state must be finite with q of shape ({self.pristine.nq},) and v of shape ({self.pristine.nv},), "
                f"got {q_arr.tolist()} and {v_arr.tolist()}"
            )
        return q_arr, v_arr


def payload_pi(mass: float, com: NDArray[np.float64], inertia_about_com: NDArray[np.float64]) -> NDArray[np.float64]:
    """The ten parameters of a payload of ``mass`` [kg] at ``com`` [m] (body frame, shape ``(3,)``) with inertia
    ``I_c`` [kg m^2] about its centre (shape ``(3, 3)``): ``(m, m c, I_o)`` with ``I_o = I_c + m (c^T c 1 - c c^T)``
    in the order ``Ixx Iyy Izz Ixy Ixz Iyz``, shape ``(10,)``."""
    c = np.asarray(com, dtype=float)
    about_origin = np.asarray(inertia_about_com, dtype=float) + mass * (float(c @ c) * np.eye(3) - np.outer(c, c))
    return np.array([mass, *(mass * c), *(about_origin[i, j] for i, j in ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2)))])


def _vertices(lo: NDArray[np.float64], hi: NDArray[np.float64]) -> list[tuple[NDArray[np.float64], str]]:
    """The vertices of the box ``[lo, hi]`` (each once: a coordinate with ``lo = hi`` is not split) with their bits
    (``1``: the upper bound of a free coordinate), ``2^free`` of them."""
    free = [j for j in range(lo.size) if hi[j] > lo[j]]
    out = []
    for corner in product((0, 1), repeat=len(free)):
        theta = lo.astype(float).copy()
        for j, bit in zip(free, corner):
            theta[j] = hi[j] if bit else lo[j]
        out.append((theta, "".join(str(b) for b in corner)))
    return out


def _triangle_moments(r: NDArray[np.float64], max_moment: float) -> NDArray[np.float64]:
    """Principal moments in ``[0, max_moment]`` from unit draws ``r`` (shape ``(3,)``), the largest cut to the sum of
    the other two (the triangle inequality of a physical body)."""
    moments = np.sort(np.asarray(r, dtype=float) * max_moment)
    moments[2] = min(moments[2], moments[0] + moments[1])
    return moments


def _rotation(r: NDArray[np.float64]) -> NDArray[np.float64]:
    """A rotation matrix from three unit draws (a uniform random quaternion, Shoemake's method), shape ``(3, 3)``."""
    a, b, c = (float(x) for x in r)
    quat = np.array([
        np.sqrt(1 - a) * np.sin(2 * np.pi * b), np.sqrt(1 - a) * np.cos(2 * np.pi * b),
        np.sqrt(a) * np.sin(2 * np.pi * c), np.sqrt(a) * np.cos(2 * np.pi * c),
    ])
    flat = np.zeros(9)
    mujoco.mju_quat2Mat(flat, quat)
    return flat.reshape(3, 3)
