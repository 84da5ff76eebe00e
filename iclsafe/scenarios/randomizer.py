"""How a campaign draws an episode of a scenario and builds it: the hook a scenario provides.

Every ready-made scenario defines its randomizer in its own module, beside its settings and builder
(:data:`iclsafe.ready_made.NAMES`); a campaign (:mod:`iclsafe.campaign`) only calls it.
"""

from __future__ import annotations

import itertools
import math
from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import mjcf
from ..episode import EpisodeSpec
from ..exceptions import ConfigurationError
from ..filter import DEFAULT_SOLVER
from ..parameters import Ball, Box, ParameterSet
from .check import keeps_start
from .mujoco_truth import joint_box
from .scenario import Scenario


class ScenarioRandomizer(ABC):
    """Draws one episode of a scenario from its seed and builds it in a mode.

    Subclass it for a scenario of your own (``iclsafe campaign mypkg.mod:factory`` calls
    ``factory()`` and expects one of these). What is drawn, in this order, from
    ``numpy.random.default_rng(seed)``:

    1. the true ``theta``: uniform in ``Theta`` (:meth:`sample_theta`); for a box ``Theta`` the
       episodes ``0 .. 2^p - 1`` take its corners instead (the uniform draw is still made, so the
       stream is the same either way);
    2. ``theta_hat_0``: uniform in ``Theta`` (:meth:`sample_theta_hat_0`);
    3. the reference's phase, uniform in ``[0, 2 pi)``, and size factor, uniform in :attr:`scale_range`;
    4. the ICL gain factor, log-uniform in :attr:`gain_range` (drawn always, used only with
       ``randomize_gain``);
    5. the start at rest: configurations uniform in :meth:`configuration_box` until one has every
       ``h_i < -margin`` and ``psi_i <= 0`` and passes the robust start check over
       :attr:`check_duration` seconds (:meth:`~iclsafe.scenarios.Scenario.check`: icl is the robust
       filter until its first data, so a start the robust rows cannot keep would end icl's episode
       too); rejection, at most :attr:`max_tries` candidates, of which the checks rejected are counted
       (``EpisodeSpec.check_rejected``).

    Attributes:
        name: The scenario's name.
        margin: How far strictly inside the safe set a start must be (in ``h``'s units).
        scale_range: Range of the reference's size factor [-].
        gain_range: Range of the ICL gain factor [-] (log-uniform).
        max_tries: Candidate starts before the draw gives up (``ConfigurationError``).
        check_duration: Seconds of the robust start check (0: no check).
        max_check_rejections: Starts the check may reject before the draw gives up (``ConfigurationError``).
    """

    name: str = "scenario"
    margin: float = 0.02
    scale_range: tuple[float, float] = (0.8, 1.2)
    gain_range: tuple[float, float] = (0.5, 2.0)
    max_tries: int = 10_000
    check_duration: float = 1.0
    max_check_rejections: int = 50

    @abstractmethod
    def parameter_set(self) -> ParameterSet:
        """``Theta``: where the truth and the initial estimate are drawn."""

    @abstractmethod
    def configuration_box(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Lower and upper corners, shape ``(nq,)`` each, of the box the starts are drawn from."""

    @abstractmethod
    def build(self, episode: EpisodeSpec, mode: str, solver: str = DEFAULT_SOLVER) -> Scenario:
        """The scenario of ``episode`` in ``mode`` (``episode.q0 is None``: the scenario's own start, used while drawing)."""

    def corners(self) -> list[NDArray[np.float64]]:
        """The corners of a box ``Theta`` (corner ``j`` takes the upper bound where bit ``k`` of ``j`` is set); none otherwise."""
        theta = self.parameter_set()
        if not isinstance(theta, Box):
            return []
        lo, hi = theta.lower, theta.upper
        return [np.where(np.array(bits[::-1], dtype=bool), hi, lo) for bits in itertools.product((0, 1), repeat=lo.size)]

    def sample_theta(self, rng: np.random.Generator) -> NDArray[np.float64]:
        """A point uniform in ``Theta`` (a box or a ball exactly; any other set by rejection in its bounding box)."""
        theta = self.parameter_set()
        if isinstance(theta, Box):
            return rng.uniform(theta.lower, theta.upper)
        if isinstance(theta, Ball):
            return _uniform_in_ball(rng, theta.center, theta.radius)
        lo, hi = theta.bounding_box()
        for _ in range(self.max_tries):
            candidate = rng.uniform(lo, hi)
            if theta.contains(candidate):
                return candidate
        raise ConfigurationError(f"could not draw a point of Theta={theta.describe()} in {self.max_tries} tries")

    def sample_theta_hat_0(self, rng: np.random.Generator, theta_true: NDArray[np.float64]) -> NDArray[np.float64]:
        """The initial estimate: uniform in ``Theta`` (override to add conditions, e.g. the paper example's ``vartheta_bar``)."""
        return self.sample_theta(rng)

    def draw(self, index: int, seed: np.random.SeedSequence, randomize_gain: bool = False) -> EpisodeSpec:
        """Episode ``index`` from its seed (deterministic: the same seed gives the same episode, in any process).

        Raises:
            ConfigurationError: No start strictly inside the safe set was found.
        """
        rng = np.random.default_rng(seed)
        uniform = self.sample_theta(rng)
        corners = self.corners()
        theta_true = corners[index] if index < len(corners) else uniform
        theta_hat_0 = self.sample_theta_hat_0(rng, theta_true)
        phase = float(rng.uniform(0.0, 2.0 * math.pi))
        scale = float(rng.uniform(*self.scale_range))
        gain = float(math.exp(rng.uniform(math.log(self.gain_range[0]), math.log(self.gain_range[1]))))
        spec = EpisodeSpec(
            episode=int(index), seed_entropy=int(seed.entropy), seed_spawn_key=tuple(int(k) for k in seed.spawn_key),  # type: ignore[arg-type]
            theta_true=tuple(float(x) for x in theta_true), theta_hat_0=tuple(float(x) for x in theta_hat_0), q0=None,
            reference_phase=phase, reference_scale=scale, icl_gain_factor=gain if randomize_gain else 1.0,
        )
        q0, tries, rejected = self.sample_start(rng, spec)
        return EpisodeSpec(**{**spec.__dict__, "q0": tuple(float(x) for x in q0), "start_tries": tries, "check_rejected": rejected})

    def sample_start(self, rng: np.random.Generator, spec: EpisodeSpec) -> tuple[NDArray[np.float64], int, int]:
        """A configuration at rest strictly inside the safe set (every ``h_i < -margin``, every ``psi_i <= 0``)
        that passes the robust start check; the candidates it took, and how many of them the check rejected."""
        probe = self.build(spec, "robust")
        lo, hi = self.configuration_box()
        rejected = 0
        for tries in range(1, self.max_tries + 1):
            q = rng.uniform(lo, hi)
            h, psi = barrier_values(probe, q)
            if not (np.all(h < -self.margin) and np.all(psi <= 0.0)):
                continue
            if self.check_duration > 0.0:
                candidate = self.build(EpisodeSpec(**{**spec.__dict__, "q0": tuple(float(x) for x in q)}), "robust")
                if not keeps_start(candidate, self.check_duration):
                    rejected += 1
                    if rejected > self.max_check_rejections:
                        raise ConfigurationError(
                            f"{self.name}: the robust start check rejected {rejected} starts of episode {spec.episode} "
                            f"(the robust filter over Theta cannot keep them for {self.check_duration:g} s; "
                            "`iclsafe check` says which rows fail): narrow Theta or the start box"
                        )
                    continue
            return q, tries, rejected
        raise ConfigurationError(
            f"{self.name}: no start with every h_i < -{self.margin:g} found in {self.max_tries} draws from the box "
            f"{lo.tolist()} .. {hi.tolist()}"
        )


class JointRangeRandomizer(ScenarioRandomizer):
    """A randomizer of a MuJoCo scenario whose settings ``config`` hold the box ``Theta`` (``theta_lower``,
    ``theta_upper``) and the designed start ``initial_q``: the starts are drawn in the model's joint ranges, within
    :attr:`start_width` of ``initial_q`` in every joint when that is set (the ready-made arms)."""

    start_width: float | None = None
    """[rad] or [m] How far from ``config.initial_q`` the starts are drawn in each joint; ``None``: the whole ranges."""

    def __init__(self, config: Any, model: str | Path) -> None:
        self.config = config
        self.model = model
        self._box = joint_box(mjcf.load_model(model))

    def parameter_set(self) -> ParameterSet:
        return Box(self.config.theta_lower, self.config.theta_upper)

    def configuration_box(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        lo, hi = self._box
        if self.start_width is None:
            return lo.copy(), hi.copy()
        q = np.asarray(self.config.initial_q, dtype=float)
        return np.maximum(q - self.start_width, lo), np.minimum(q + self.start_width, hi)


def scaled_gain(config: Any, episode: EpisodeSpec) -> dict[str, Any]:
    """The ICL gain an episode sets on settings with a scale-free ``icl_rate`` or, where that is ``None``, an
    ``icl_gain``: that one times the episode's gain factor."""
    if config.icl_rate is not None:
        return {"icl_rate": config.icl_rate * episode.icl_gain_factor}
    return {"icl_gain": config.icl_gain * episode.icl_gain_factor}


def episode_overrides(config: Any, episode: EpisodeSpec) -> dict[str, Any]:
    """The config fields an episode sets on the ready-made scenarios that tune ``icl_gain`` and draw an
    elliptic reference: the estimate, the reference's size and phase, the gain factor, the start."""
    return dict(
        theta_hat_0=tuple(episode.theta_hat_0),
        reference_radii=tuple(episode.reference_scale * np.asarray(config.reference_radii)),
        reference_phase=episode.reference_phase,
        icl_gain=config.icl_gain * episode.icl_gain_factor,
        initial_q=config.initial_q if episode.q0 is None else tuple(episode.q0),
    )


def barrier_values(scenario: Scenario, q: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``h`` and ``psi`` of every barrier of ``scenario`` at configuration ``q``, at rest (moves the scenario's plant there)."""
    loop = scenario.loop
    v = np.zeros_like(loop.plant.state()[1])
    loop.plant.reset(np.asarray(q, dtype=float), v)
    loop.dynamics.update(np.asarray(q, dtype=float), v, 0.0)
    rows = loop.initial_rows()
    return np.asarray(rows.h, dtype=float), np.asarray(rows.psi, dtype=float)


def _uniform_in_ball(rng: np.random.Generator, center: NDArray[np.float64], radius: float) -> NDArray[np.float64]:
    direction = rng.standard_normal(center.size)
    direction /= np.linalg.norm(direction)
    return center + radius * rng.uniform() ** (1.0 / center.size) * direction
