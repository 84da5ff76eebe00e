"""Changes of the true parameters during a run (a load picked up, a surface whose damping changes).

The certificate of eq. 10 assumes ``theta`` constant; a change breaks it, and the estimator's
self-check is what finds out (:mod:`iclsafe.estimator.icl`). A :class:`TruthChange` is applied
to the plant between two physics steps; the controller never reads it.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..exceptions import ConfigurationError
from ..parameters import ParameterSet

_SYNTAX = re.compile(r"^\s*(?P<time>[^:]+):(?P<name>[^=]+)=(?P<value>.+)$")


@dataclass(frozen=True)
class TruthChange:
    """Set the true parameter ``name`` to ``value`` at ``time`` [s] (before the step that starts then).

    Attributes:
        time: When [s], a physics-step time strictly inside the run.
        name: One of the scenario's ``theta_names`` (e.g. ``"mass"``, ``"damping_x"``).
        value: The new true value (the full truth must stay in ``Theta``).
    """

    time: float
    name: str
    value: float

    @classmethod
    def parse(cls, text: str) -> "TruthChange":
        """``"T:NAME=VALUE"``, e.g. ``"20:mass=2.6"``.

        Raises:
            ConfigurationError: Not of that form, or ``T``/``VALUE`` not finite numbers.
        """
        match = _SYNTAX.match(text)
        if match is None:
            raise ConfigurationError(f"change {text!r} is not of the form T:NAME=VALUE (e.g. 20:mass=2.6)")
        try:
            time, value = float(match["time"]), float(match["value"])
        except ValueError:
            raise ConfigurationError(f"change {text!r}: T and VALUE must be numbers (T:NAME=VALUE, e.g. 20:mass=2.6)") from None
        if not (math.isfinite(time) and math.isfinite(value)):
            raise ConfigurationError(f"change {text!r}: T and VALUE must be finite")
        return cls(time, match["name"].strip(), value)

    def describe(self) -> str:
        return f"{self.time:g}:{self.name}={self.value:g}"


def schedule(
    changes: Sequence[TruthChange],
    *,
    theta_names: Sequence[str],
    theta_true: NDArray[np.float64],
    parameter_set: ParameterSet,
    dt: float,
    steps: int,
) -> list[tuple[int, int, float]]:
    """``(step, parameter index, value)`` of each change, in order; checked against the run.

    Raises:
        ConfigurationError: An unknown name (the valid ones are listed), a time outside
            ``(0, duration)`` or off the step grid, or a truth that leaves ``Theta``.
    """
    names = list(theta_names)
    out: list[tuple[int, int, float]] = []
    truth = np.asarray(theta_true, dtype=float).copy()
    duration = steps * dt
    for change in sorted(changes, key=lambda c: c.time):
        if change.name not in names:
            raise ConfigurationError(f"change {change.describe()!r}: unknown parameter {change.name!r}; valid: {names}")
        step = int(round(change.time / dt))
        if not (0 < step < steps):
            raise ConfigurationError(
                f"change {change.describe()!r}: time {change.time:g} s is outside the run (0, {duration:g}) s"
            )
        if abs(step * dt - change.time) > 1e-9 * max(1.0, change.time):
            raise ConfigurationError(
                f"change {change.describe()!r}: time {change.time:g} s is not a whole number of physics steps of {dt:g} s"
            )
        index = names.index(change.name)
        truth[index] = change.value
        if not parameter_set.contains(truth):
            raise ConfigurationError(
                f"change {change.describe()!r} puts the truth at {dict(zip(names, truth.tolist()))}, outside "
                f"Theta={parameter_set.describe()}; the guarantees need it inside"
            )
        out.append((step, index, float(change.value)))
    return out
