"""Running (episode, mode) units: what every engine's workers call. Never raises for an episode's failure."""

from __future__ import annotations

import time
import traceback
from collections.abc import Sequence
from pathlib import Path

from ..cli import solver_warnings
from ..exceptions import IclSafeError
from ..episode import EpisodeSpec
from .registry import resolve
from .row import EpisodeRow
from .settings import CampaignSettings
from .units import Unit


def draw_episode(settings: CampaignSettings, episode: int) -> EpisodeSpec:
    """Episode ``episode``'s draws (deterministic in the settings and the index)."""
    return resolve(settings.scenario).draw(episode, settings.episode_seed(episode), settings.randomize_gain)


def run_unit(settings: CampaignSettings, episode: int, mode: str, *, rrd: str | Path | None = None) -> EpisodeRow:
    """Draw episode ``episode``, run it in ``mode`` for ``settings.duration`` and reduce it to a row.

    A failure becomes the row: an iclsafe error that stopped the run part-way gives ``status="stopped"``
    with the numbers so far and the message; anything else that raised (while drawing, building or
    running; a bug included) gives ``status="error"`` with the message and the seed.
    """
    return run_unit_checked(settings, episode, mode, rrd=rrd)[0]


def run_unit_checked(
    settings: CampaignSettings, episode: int, mode: str, *, rrd: str | Path | None = None,
) -> tuple[EpisodeRow, bool]:
    """:func:`run_unit`, and whether its failure may be the process's rather than the unit's.

    The flag is true for an error row from an exception iclsafe did not raise on purpose (a bug, a
    broken library state): the engines run such a unit once more on a fresh worker before they
    keep the error. Deliberate iclsafe errors (a bad start, a stop part-way) are the unit's own.
    """
    start = time.perf_counter()
    seed = settings.episode_seed(episode)
    spec: EpisodeSpec | None = None
    try:
        spec = draw_episode(settings, episode)
        scenario = resolve(settings.scenario).build(spec, mode, settings.solver)
        with solver_warnings(False):
            result = scenario.run(settings.duration, keep_trace=False, rrd=rrd)
        status = "completed" if result.summary.status == "completed" else result.summary.status
        return EpisodeRow.from_summary(
            spec, mode, result.summary, status=status, error=result.summary.stop_reason,
            wall_time_s=time.perf_counter() - start,
        ), False
    except IclSafeError as err:
        message = f"{type(err).__name__}: {err}"
        partial = getattr(err, "result", None)
        if spec is not None and partial is not None and hasattr(partial, "summary"):
            return EpisodeRow.from_summary(
                spec, mode, partial.summary, status="stopped", error=" ".join(message.split()),
                wall_time_s=time.perf_counter() - start,
            ), False
        return EpisodeRow.failed(episode, mode, seed.entropy, seed.spawn_key, message, spec=spec,  # type: ignore[arg-type]
                                 wall_time_s=time.perf_counter() - start), False
    except Exception as err:  # noqa: BLE001 - an episode's bug must not end the campaign; its row says what it was
        where = traceback.extract_tb(err.__traceback__)[-1]
        message = f"{type(err).__name__}: {err} (at {Path(where.filename).name}:{where.lineno})"
        return EpisodeRow.failed(episode, mode, seed.entropy, seed.spawn_key, message, spec=spec,  # type: ignore[arg-type]
                                 wall_time_s=time.perf_counter() - start), True


def run_units(settings: CampaignSettings, units: Sequence[Unit]) -> list[EpisodeRow]:
    """:func:`run_unit` for each unit, in order (one task of a batching engine)."""
    return [run_unit(settings, episode, mode) for episode, mode in units]


def run_units_checked(settings: CampaignSettings, units: Sequence[Unit]) -> list[tuple[EpisodeRow, bool]]:
    """:func:`run_unit_checked` for each unit, in order."""
    return [run_unit_checked(settings, episode, mode) for episode, mode in units]
