"""Sizes a campaign refuses up front, with one line: runs that cannot fit, and bookkeeping that cannot fit.

- ``--duration``: the same rule as ``iclsafe run``: the run's step count must be a whole number of
  physics steps that fits the results' 64-bit columns, and the memory the run needs (its streamed
  trace chunk and 0.1 s series, :meth:`~iclsafe.simulation.ClosedLoop.memory_estimate`) times the
  runs at once must be under 75% of the memory available (``MEMORY_FRACTION``).
- ``--episodes``: the driver's memory per unit (one byte of state while it runs, and the merged
  results table at the end) times the units must be under the same fraction.
"""

from __future__ import annotations

from typing import Any

from ..exceptions import ConfigurationError
from ..resources import available_memory, size_text
from ..resources import MEMORY_FRACTION
from .row import EpisodeRow, rows_to_table
from .settings import CampaignSettings
from .units import UnitStates

MERGE_COPIES = 3
"""How many copies of a row's Arrow bytes the driver may hold at once at the end: the tables read,
the merged table and the report's columns."""


def check_duration(settings: CampaignSettings, scenario: Any, runs_at_once: int) -> int:
    """The steps of one run of ``settings.duration``; refuses a duration that does not fit (one line): the rule of
    ``iclsafe run`` (:meth:`~iclsafe.scenarios.Scenario.check_size`) for ``runs_at_once`` runs.

    Args:
        scenario: A built scenario of the campaign (its loop gives the step and the sizes).
        runs_at_once: Runs that may hold their memory at the same time on this machine.
    """
    return int(scenario.check_size(settings.duration, keep_trace=False, runs_at_once=runs_at_once, name="--duration"))


def bytes_per_unit(settings: CampaignSettings, spec: Any) -> int:
    """The driver's memory per unit at its peak (the end's merge), from a row the size of this campaign's."""
    row = EpisodeRow.failed(0, settings.modes[0], settings.seed, (0,), "x" * 40, spec=spec)
    table = rows_to_table([row] * 256, {})
    return UnitStates.bytes_per_unit() + MERGE_COPIES * -(-table.nbytes // 256)


def check_episodes(settings: CampaignSettings, spec: Any) -> None:
    """Refuse ``--episodes`` whose bookkeeping does not fit in the memory available (one line)."""
    units = settings.episodes * len(settings.modes)
    per = bytes_per_unit(settings, spec)
    have = available_memory()
    if have is not None and units * per > MEMORY_FRACTION * have:
        raise ConfigurationError(
            f"--episodes {settings.episodes} ({units} runs) needs about {size_text(units * per)} of memory for the campaign's "
            f"bookkeeping (~{per} B per run: its state, and the merged results at the end), more than {MEMORY_FRACTION:.0%} "
            f"of the {size_text(have)} available; split it into campaigns of fewer episodes (other --seed)"
        )
