"""Where the (episode, mode) units run: the interface every engine implements."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence

from .row import EpisodeRow
from .settings import CampaignSettings
from .worker import Unit


class Engine(ABC):
    """Runs units and yields their rows as they finish (in any order: each row depends only on its unit)."""

    name: str = "engine"

    @abstractmethod
    def run(
        self, settings: CampaignSettings, units: Sequence[Unit], should_stop: Callable[[], bool],
    ) -> Iterator[EpisodeRow | None]:
        """Yield one row per unit as it finishes, and ``None`` whenever a poll found nothing new (at least every
        fraction of a second, so the caller can write what it holds on time).

        When ``should_stop()`` becomes true the engine stops promptly: units not finished are
        abandoned (no row), its workers are ended, and the iterator returns. Closing the iterator
        early does the same. A unit whose worker is lost is retried; after the retries it becomes
        an error row.
        """

    @property
    def workers(self) -> int:
        """How many units run at once (for the report)."""
        return 1
