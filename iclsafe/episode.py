"""One randomized episode: everything a run needs besides the mode, drawn from the episode's seed.

What a scenario's randomizer (:class:`iclsafe.scenarios.randomizer.ScenarioRandomizer`) draws and a campaign's row
(:mod:`iclsafe.campaign`) records; a module of its own so that the campaign driver reads it without the simulation stack.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class EpisodeSpec:
    """The draws of one episode (the same for every mode).

    Attributes:
        episode: Index ``i`` in the campaign.
        seed_entropy, seed_spawn_key: The episode's ``SeedSequence(entropy, spawn_key=...)``
            (``= SeedSequence(S).spawn(N)[i]``): enough to draw it again.
        theta_true: True parameters, shape ``(p,)`` (a corner of a box ``Theta`` for the first episodes).
        theta_hat_0: Initial estimate, shape ``(p,)``, in ``Theta``.
        q0: Initial configuration (at rest), shape ``(nq,)``; ``None`` only while the start is being drawn.
        reference_phase: Phase of the reference [rad].
        reference_scale: Factor on the reference's size [-].
        icl_gain_factor: Factor on the scenario's ICL gain (``1`` unless the gain is randomized) [-].
        start_tries: How many candidate starts were drawn before one was strictly inside the safe set
            and passed the robust start check.
        check_rejected: How many of them were strictly inside the safe set but failed the robust start
            check (:meth:`~iclsafe.scenarios.Scenario.check`: the robust filter, which icl is until its
            first data, could not keep them for the first second).
    """

    episode: int
    seed_entropy: int
    seed_spawn_key: tuple[int, ...]
    theta_true: tuple[float, ...]
    theta_hat_0: tuple[float, ...]
    q0: tuple[float, ...] | None
    reference_phase: float
    reference_scale: float
    icl_gain_factor: float
    start_tries: int = 0
    check_rejected: int = 0
