"""Where the (episode, mode) units run: the interface every engine implements."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator

from .row import EpisodeRow
from .settings import CampaignSettings
from .units import Unit


class Engine(ABC):
    """Runs units and yields their rows as they finish (in any order: each row depends only on its unit).

    An engine may need setting up before it runs (a Ray connection): :meth:`start` does that and
    may fail with a one-line error before anything is written; :meth:`close` undoes it. Both are
    optional (``run`` starts the engine itself) and idempotent; an engine is also a context manager.

    Attributes:
        notes: Lines for the user about how the engine was set up (e.g. ``--workers`` capped at the cores).
    """

    name: str = "engine"
    notes: list[str]

    @abstractmethod
    def run(
        self, settings: CampaignSettings, units: Iterable[Unit], should_stop: Callable[[], bool],
    ) -> Iterator[EpisodeRow | None]:
        """Yield one row per unit as it finishes, and ``None`` whenever a poll found nothing new (at least every
        fraction of a second, so the caller can write what it holds on time).

        ``units`` may be a lazy iterable (with ``len()`` if the engine needs the count): an engine
        takes units from it only as it has room for them, never all at once.

        When ``should_stop()`` becomes true the engine stops promptly: units not finished are
        abandoned (no row), its workers are ended, and the iterator returns. Closing the iterator
        early does the same. A worker's death costs only the unit(s) it held, which are run again
        on a fresh worker; a unit is an error row only when it fails by itself there.
        """

    def prepare(self, settings: CampaignSettings) -> None:
        """Get ready to run units of ``settings`` while the caller does other work (the local engine starts its
        workers, which load the simulation stack meanwhile); nothing by default. :meth:`close` undoes it."""

    def start(self) -> None:
        """Set the engine up (nothing by default)."""

    def close(self) -> None:
        """Undo :meth:`start` (nothing by default)."""

    def __enter__(self) -> "Engine":
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def workers(self) -> int:
        """How many units run at once (for the report)."""
        return 1
