"""Ray: the units in batches, as tasks on a local Ray or an existing cluster (``pip install 'iclsafe[ray]'``)."""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterator, Sequence
from typing import Any

from ..exceptions import ConfigurationError
from .engine import Engine
from .row import EpisodeRow
from .settings import CampaignSettings
from .worker import Unit, run_units

POLL_SECONDS = 0.2


class RayEngine(Engine):
    """Batches of units as Ray tasks, collected with ``ray.wait`` as they finish.

    A task whose worker dies is retried by Ray (``max_retries``); a task that still fails gives
    error rows for its units. Every node must have iclsafe (and a ``module:factory`` scenario's
    module) importable.

    Args:
        workers: CPUs of a local Ray started here (default: every core); ignored with ``address``.
        address: An existing cluster's address (``auto``, ``ray://host:10001``, ``host:6379``); ``None``
            starts a local Ray for the campaign and stops it at the end.
        batch_size: Units per task (default: about four tasks per CPU, at most 16 units each, so
            each task is long enough for Ray and the load still balances).
        max_retries: Ray's retries of a task after its worker was lost.
    """

    name = "ray"

    def __init__(
        self, workers: int | None = None, address: str | None = None, batch_size: int | None = None, max_retries: int = 3,
    ) -> None:
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ConfigurationError("--engine ray needs Ray: pip install 'iclsafe[ray]'") from None
        if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
            raise ConfigurationError(f"--workers must be a positive whole number, got {workers!r}")
        self._workers = workers
        self.address = address
        self.batch_size = batch_size
        self.max_retries = max_retries
        self._cpus = workers or 1

    @property
    def workers(self) -> int:
        return self._cpus

    def run(self, settings: CampaignSettings, units: Sequence[Unit], should_stop: Callable[[], bool]) -> Iterator[EpisodeRow | None]:
        import ray

        started = not ray.is_initialized()
        if started:
            kwargs: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.WARNING, "log_to_driver": False}
            if self.address is not None:
                ray.init(address=self.address, **kwargs)
            else:
                ray.init(num_cpus=self._workers, **kwargs)
        try:
            self._cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
            size = self.batch_size or max(1, min(16, math.ceil(len(units) / (4 * self._cpus))))
            task = ray.remote(num_cpus=1, max_retries=self.max_retries)(run_units)
            pending = {task.remote(settings, list(units[k:k + size])): list(units[k:k + size]) for k in range(0, len(units), size)}
            try:
                while pending:
                    if should_stop():
                        return
                    ready, _ = ray.wait(list(pending), num_returns=1, timeout=POLL_SECONDS)
                    if not ready:
                        yield None
                    for ref in ready:
                        batch = pending.pop(ref)
                        try:
                            rows = ray.get(ref)
                        except Exception as err:  # noqa: BLE001 - lost after the retries: the units become error rows
                            rows = [_lost(settings, unit, err) for unit in batch]
                        yield from rows
            finally:
                for ref in pending:
                    ray.cancel(ref, force=True)
        finally:
            if started:
                ray.shutdown()


def _lost(settings: CampaignSettings, unit: Unit, err: BaseException) -> EpisodeRow:
    seed = settings.episode_seed(unit[0])
    return EpisodeRow.failed(unit[0], unit[1], seed.entropy, seed.spawn_key, f"ray task failed: {type(err).__name__}: {err}")  # type: ignore[arg-type]
