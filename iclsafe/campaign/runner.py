"""Running a campaign: the units not yet finished, through an engine, into the results file."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from typing import Any

from ..exceptions import StorageError
from ..signals import stop_on_signals  # noqa: F401 - re-exported: iclsafe.campaign.stop_on_signals
from .engine import Engine
from .settings import CampaignSettings
from .store import ResultStore
from .units import PendingUnits, pending_from_done

FLUSH_SECONDS = 1.0
"""A finished row is written (as part of a part file) within about this long [s]; rows finishing closer
together share a part file."""


class CampaignStop:
    """A request to stop the campaign (as :class:`iclsafe.simulation.StopRequest`, which it mirrors: the driver
    does not load the simulation stack).

    Attributes:
        reason: Why (``"SIGTERM"``, ...), or ``None`` while no stop is requested.
        signal: The signal number that asked, if any.
        finalising: Set while the rows are written at the end (signals are then only noted).
    """

    def __init__(self) -> None:
        self.reason: str | None = None
        self.signal: int | None = None
        self.finalising = False

    def request(self, reason: str, signum: int | None = None) -> None:
        """Ask the campaign to stop (the first request wins)."""
        if self.reason is None:
            self.reason = reason
            self.signal = signum


@dataclass(frozen=True)
class CampaignOutcome:
    """How a campaign call went.

    Attributes:
        skipped: Units already in the results file (``--resume``).
        ran: Units finished in this call.
        total: ``episodes * len(modes)``.
        rows: Rows in the results file at the end.
        interrupted: The signal's name if SIGINT/SIGTERM stopped it, else ``None``.
        wall_time_s: Wall time of this call [s].
    """

    skipped: int
    ran: int
    total: int
    rows: int
    interrupted: str | None
    wall_time_s: float


def run_campaign(
    settings: CampaignSettings,
    store: ResultStore,
    engine: Engine,
    *,
    stop: Any,
    units: PendingUnits | None = None,
    done: set[tuple[int, str]] | None = None,
    progress: bool | None = None,
    flush_seconds: float = FLUSH_SECONDS,
) -> CampaignOutcome:
    """Run the ``units`` still to do (from :meth:`ResultStore.open`; or every unit not in ``done``) and write
    the rows as they finish.

    ``stop`` is a :class:`CampaignStop` (or an :class:`iclsafe.simulation.StopRequest`): a stop request
    (SIGINT/SIGTERM through :func:`stop_on_signals`) ends the engine's workers; every row finished so far
    is written and the file consolidated before this returns.

    Args:
        progress: Show a progress bar (``None``: only on a terminal).

    Raises:
        StorageError: A part or the merged file could not be written (a full disk): the engine is
            stopped, the rows already on disk are kept, nothing partial is left; ``--resume``
            continues once there is space.
    """
    from tqdm import tqdm

    start = time.perf_counter()
    if units is None:
        units = pending_from_done(settings, done)
    total = settings.episodes * len(settings.modes)
    todo = len(units)
    pending: list = []
    ran = 0
    last_flush = time.monotonic()
    bar = tqdm(total=total, initial=total - todo, unit="run", desc=settings.scenario, disable=(not progress) if progress is not None else None, file=sys.stderr)
    rows = 0
    failure: StorageError | None = None
    try:
        rows_iter = engine.run(settings, units, lambda: stop.reason is not None)
        try:
            for row in rows_iter:
                if row is not None:
                    pending.append(row)
                    ran += 1
                    bar.update(1)
                if pending and time.monotonic() - last_flush >= flush_seconds:
                    batch, pending = pending, []
                    store.append(batch)
                    last_flush = time.monotonic()
        except StorageError as err:
            failure = err  # the disk is full: stop the workers (below), keep what is on disk
        finally:
            rows_iter.close()  # type: ignore[attr-defined]
    finally:
        stop.finalising = True  # a second signal now only waits for the rows to be written
        bar.close()
        if failure is None:
            try:
                store.append(pending)
            except StorageError as err:
                failure = err
        try:
            rows = store.consolidate()
        except StorageError as err:
            failure = failure or err  # the parts are whole and stay: reading and --resume see them
    if failure is not None:
        raise failure
    return CampaignOutcome(
        skipped=total - todo, ran=ran, total=total, rows=rows, interrupted=stop.reason,
        wall_time_s=time.perf_counter() - start,
    )
