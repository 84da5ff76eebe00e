"""The default engine: a pool of worker processes on this machine."""

from __future__ import annotations

import multiprocessing
import os
import signal
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from ..exceptions import ConfigurationError
from .engine import Engine
from .row import EpisodeRow
from .settings import CampaignSettings
from .worker import Unit, run_unit

POLL_SECONDS = 0.2

SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
"""Set for the workers (unless already set): each runs one episode of tiny matrices, and BLAS threads of
several workers would only compete for the same cores."""


def _init_worker() -> None:
    """Workers leave SIGINT to the parent (a Ctrl-C reaches the whole process group), which ends them itself."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class LocalEngine(Engine):
    """A process pool (``spawn``: fresh interpreters, no forked threads) of ``workers`` processes, one unit per task.

    Args:
        workers: Processes (default: every core, ``os.cpu_count()``).
        max_retries: Times a unit is run again after its worker process died (then it is an error row).
    """

    name = "local"

    def __init__(self, workers: int | None = None, max_retries: int = 2) -> None:
        if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
            raise ConfigurationError(f"--workers must be a positive whole number, got {workers!r}")
        self._workers = workers or os.cpu_count() or 1
        self.max_retries = max_retries

    @property
    def workers(self) -> int:
        return self._workers

    def run(self, settings: CampaignSettings, units: Sequence[Unit], should_stop: Callable[[], bool]) -> Iterator[EpisodeRow | None]:
        saved = {k: os.environ.get(k) for k in SINGLE_THREAD_ENV}
        for key, value in SINGLE_THREAD_ENV.items():
            os.environ.setdefault(key, value)  # inherited by the spawned workers
        try:
            yield from self._run(settings, units, should_stop)
        finally:
            for key, old in saved.items():
                if old is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = old

    def _run(self, settings: CampaignSettings, units: Sequence[Unit], should_stop: Callable[[], bool]) -> Iterator[EpisodeRow | None]:
        attempts: dict[Unit, int] = {}
        todo = list(units)
        while todo:
            lost: list[Unit] = []
            executor = ProcessPoolExecutor(
                max_workers=min(self._workers, len(todo)), mp_context=multiprocessing.get_context("spawn"),
                initializer=_init_worker,
            )
            try:
                futures: dict[Future[EpisodeRow], Unit] = {executor.submit(run_unit, settings, e, m): (e, m) for e, m in todo}
                todo = []
                while futures:
                    if should_stop():
                        return
                    done, _ = wait(futures, timeout=POLL_SECONDS, return_when=FIRST_COMPLETED)
                    if not done:
                        yield None
                    for future in done:
                        unit = futures.pop(future)
                        try:
                            row = future.result()
                        except BrokenProcessPool:
                            lost.append(unit)
                            continue
                        yield row
            finally:
                _terminate(executor)
            for unit in lost:
                attempts[unit] = attempts.get(unit, 0) + 1
                if attempts[unit] > self.max_retries:
                    seed = settings.episode_seed(unit[0])
                    yield EpisodeRow.failed(
                        unit[0], unit[1], seed.entropy, seed.spawn_key,  # type: ignore[arg-type]
                        f"worker process died {attempts[unit]} times while running this unit (or a unit beside it)",
                    )
                else:
                    todo.append(unit)


def _terminate(executor: ProcessPoolExecutor) -> None:
    """Stop the pool now: cancel what has not started and end the worker processes (running units are abandoned)."""
    processes = list(getattr(executor, "_processes", {}).values())  # no public way before Python 3.14
    executor.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        if process.is_alive():
            process.terminate()
    for process in processes:
        process.join(timeout=5)
        if process.is_alive():
            process.kill()
