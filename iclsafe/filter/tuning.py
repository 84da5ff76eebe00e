"""How the safety filter solves a step: the knobs every ready-made scenario leaves at their defaults."""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..exceptions import ConfigurationError

RELAX_RADIUS = 10.0
"""The default ``relax_radius`` (in units of ``1 + ||u_nom||_inf``)."""


@dataclass(frozen=True)
class FilterTuning:
    """How :class:`~iclsafe.filter.SafetyFilter` solves a step (its ``tuning``); checked when made.

    Args:
        on_infeasible: ``"relax"`` (default: the least-violation input, counted as infeasible; see
            :mod:`~iclsafe.filter.safety_filter`) or ``"raise"`` (:class:`~iclsafe.exceptions.NoSolutionFound`).
        slack_penalty: The weight of the slacks in the relaxed QP (on scaled rows) relative to the largest
            ``input_weight``, ``> 0``.
        active_tolerance: ``u`` counts as changed when it differs from the clipped nominal by more than this times
            ``1 + ||u_nom||_inf`` (in any entry).
        linearisations: How many times a step may build its rows (at the nominal input, then at each answer),
            a whole number ``>= 1``.
        relax_radius: How far an infeasible step's input may go from the nominal in an input without actuator
            limits, in units of ``1 + ||u_nom||_inf``, ``> 0`` and finite.
        restore: When no answer of the linearisations passes the exact check, search the rows' models for an input
            inside them before calling the step infeasible (up to 3 more builds of the rows). ``False``: steps 1-3
            only. With ``on_infeasible="raise"`` the first QP without a solution raises, before the search.
        compiled: Use the compiled kernels for the per-step bookkeeping when ``Theta`` is a ``Box`` or a ``Ball``
            (``False``: always the NumPy reference).

    Raises:
        ConfigurationError: A value out of its range (the message names it and what is valid).
    """

    on_infeasible: str = "relax"
    slack_penalty: float = 1e6
    active_tolerance: float = 1e-6
    linearisations: int = 5
    relax_radius: float = RELAX_RADIUS
    restore: bool = True
    compiled: bool = True

    def __post_init__(self) -> None:
        if self.on_infeasible not in ("relax", "raise"):
            raise ConfigurationError(f"on_infeasible must be 'relax' or 'raise', got {self.on_infeasible!r}")
        if not (isinstance(self.slack_penalty, (int, float)) and math.isfinite(self.slack_penalty) and self.slack_penalty > 0):
            raise ConfigurationError(f"slack_penalty must be positive, got {self.slack_penalty!r}")
        if not (isinstance(self.active_tolerance, (int, float)) and math.isfinite(self.active_tolerance) and self.active_tolerance >= 0):
            raise ConfigurationError(f"active_tolerance must be finite and >= 0, got {self.active_tolerance!r}")
        lin = self.linearisations
        if isinstance(lin, bool) or not isinstance(lin, (int, float)) or int(lin) != lin or lin < 1:
            raise ConfigurationError(f"linearisations must be a whole number >= 1, got {lin!r}")
        radius = self.relax_radius
        if not (isinstance(radius, (int, float)) and math.isfinite(radius) and radius > 0):
            raise ConfigurationError(f"relax_radius must be positive and finite, got {radius!r}")
