"""The default engine: a pool of worker processes on this machine, one unit per worker at a time.

Each worker is a fresh interpreter (``spawn``) with its own pipe, and holds one unit at a time, so
the driver always knows which unit a worker was running:

- a worker that dies (a crash, a kill, the OOM killer) costs only the unit it held: that unit is
  run again on a fresh worker (a new process that has run nothing before), and only when it has
  killed ``max_retries + 1`` workers, the last ones fresh, does it become an error row; every other
  unit goes on untouched;
- an error row from an unexpected exception on a worker that had run other units first is run
  once more on a fresh worker, and kept only if it fails there too (the worker's state may have
  been the cause);
- workers end with the driver, however it ends: each asks the kernel for SIGKILL when its parent
  dies (``prctl(PR_SET_PDEATHSIG)`` on Linux), polls its parent otherwise, and leaves when its pipe
  closes.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from multiprocessing.connection import Connection, wait
from pathlib import Path
from typing import Any, NoReturn

from ..exceptions import ConfigurationError
from .engine import Engine
from .row import EpisodeRow
from .settings import CampaignSettings
from .units import Unit

POLL_SECONDS = 0.2
PARENT_POLL_SECONDS = 0.5

SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
"""Set for the workers (unless already set): each runs one episode of tiny matrices, and BLAS threads of
several workers would only compete for the same cores."""


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity where known, else ``os.cpu_count()``)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def capped_workers(workers: int | None, what: str = "--workers") -> tuple[int, str | None]:
    """``workers`` (default: every core) capped at the usable cores, and a note if it was capped."""
    cores = usable_cores()
    if workers is None:
        return cores, None
    if workers > cores:
        return cores, f"{what} {workers} is more than the {cores} core(s) here; using {cores}"
    return workers, None


def check_workers(workers: Any) -> None:
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ConfigurationError(f"--workers must be a positive whole number, got {workers!r}")


# ------------------------------------------------------------------------------------- the worker side
def die_with_parent(parent: int) -> None:
    """End this process when ``parent`` ends: the kernel's parent-death signal (Linux), else a polling thread.

    Also makes this process the leader of a process group of its own, so that the driver can end it
    together with any helper process it started (:func:`end_group`; some libraries run a small
    ``python -c`` while they load, which would otherwise print a broken-pipe traceback), and so that
    a Ctrl-C to the terminal reaches only the driver, which ends the workers itself.
    """
    try:
        os.setpgid(0, 0)
    except OSError:
        pass
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the signal was asked for
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(PARENT_POLL_SECONDS)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="iclsafe-parent-watch", daemon=True).start()


def end_group(process: Any) -> None:
    """SIGKILL the process group of a worker (see :func:`die_with_parent`), or the worker alone if it has none yet."""
    pid = process.pid
    if pid is None:
        return
    try:
        if os.getpgid(pid) == pid:
            os.killpg(pid, signal.SIGKILL)
            return
    except OSError:
        pass
    try:
        process.kill()
    except (OSError, ValueError):
        pass


def _serve(conn: Connection, parent: int, settings: CampaignSettings, early: bool = False) -> None:
    """A worker: run the units the driver sends, one at a time, until ``None`` or the pipe closes.

    ``early``: started while the driver still checks the scenario (:meth:`LocalEngine.prepare`), so it loads the
    simulation stack at once instead of on its first unit."""
    die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # a Ctrl-C reaches the whole process group; the driver ends us
    if early:
        from . import worker  # noqa: F401 - loaded now, while the driver's check runs
    while True:
        try:
            message = conn.recv()
        except (EOFError, OSError):
            _leave()
        if message is None:
            _leave()
        from .worker import run_unit_checked  # here: the driver never loads the simulation stack

        episode, mode, rrd = message
        result = run_unit_checked(settings, episode, mode, rrd=rrd)
        try:
            conn.send(result)
        except (BrokenPipeError, OSError):
            _leave()


def _leave() -> NoReturn:
    """End this worker now: its ``atexit`` handlers and the standard streams' buffers, then ``os._exit``. A spawned
    process otherwise tears its interpreter down module by module, ~0.5 s with MuJoCo, Numba and LLVM loaded, and the
    driver waits for each (nothing of a unit is left to write: its row went through the pipe, its recording was
    closed with the run)."""
    import atexit

    try:
        atexit._run_exitfuncs()
        sys.stdout.flush()
        sys.stderr.flush()
    finally:
        os._exit(0)


# ------------------------------------------------------------------------------------- the driver side
class _Slot:
    """One worker process and what it holds."""

    def __init__(self, ctx: Any, settings: CampaignSettings, early: bool = False) -> None:
        mine, theirs = ctx.Pipe(duplex=True)
        self.settings = settings
        self.process = ctx.Process(target=_serve, args=(theirs, os.getpid(), settings, early), daemon=True, name="iclsafe-worker")
        self.process.start()
        theirs.close()
        self.conn: Connection = mine
        self.unit: Unit | None = None
        self.ran = 0  # units finished here

    @property
    def fresh(self) -> bool:
        return self.ran == 0 and self.unit is None

    def send(self, unit: Unit, rrd: str | None = None) -> None:
        self.unit = unit
        self.conn.send((unit[0], unit[1], rrd))

    def receive(self) -> tuple[EpisodeRow, bool] | None:
        """The unit's result, or ``None`` if the worker died without one."""
        try:
            if self.conn.poll():
                return self.conn.recv()  # type: ignore[no-any-return]
        except (EOFError, OSError):
            pass
        return None

    def death(self) -> str:
        self.process.join(timeout=5)
        code = self.process.exitcode
        if code is None:
            return "its pipe closed"
        if code < 0:
            try:
                return f"killed by {signal.Signals(-code).name}"
            except ValueError:
                return f"killed by signal {-code}"
        return f"exit status {code}"

    def end(self, now: bool) -> None:
        """End the worker: ask it to leave (``now=False``) or terminate it; then make sure it is gone."""
        if not now and self.process.is_alive():
            try:
                self.conn.send(None)
            except (BrokenPipeError, OSError):
                pass
            self.process.join(timeout=5)
        if self.process.is_alive():
            end_group(self.process)  # a unit abandoned: nothing of it is kept, so no grace period
            self.process.join(timeout=5)
        self.conn.close()
        try:
            self.process.close()
        except ValueError:
            pass


class LocalEngine(Engine):
    """A pool of ``workers`` processes (``spawn``: fresh interpreters, no forked threads), one unit each at a time.

    Args:
        workers: Processes (default: every core); more than the cores is capped (see :attr:`notes`).
        max_retries: Times a unit is run again on a fresh worker after its worker process died
            (then it is an error row).
    """

    name = "local"

    def __init__(self, workers: int | None = None, max_retries: int = 2) -> None:
        check_workers(workers)
        self._workers, note = capped_workers(workers)
        self.notes: list[str] = [note] if note else []
        self.max_retries = max_retries
        self._early: list[_Slot] = []  # workers started by prepare(), not yet handed to a run

    @property
    def workers(self) -> int:
        return self._workers

    def prepare(self, settings: CampaignSettings) -> None:
        """Start the workers now, so that they load the simulation stack (~1-2 s each) while the caller still checks
        the scenario; the next :meth:`run` with these ``settings`` takes them. :meth:`close` ends those not taken."""
        if self._early:
            return
        with single_threaded_workers():
            ctx = multiprocessing.get_context("spawn")
            self._early = [_Slot(ctx, settings, early=True) for _ in range(self._workers)]

    def _take_early(self, settings: CampaignSettings) -> list[_Slot]:
        """The workers :meth:`prepare` started, for a run of ``settings`` (others, and any that died, are ended)."""
        early, self._early = self._early, []
        taken = [slot for slot in early if slot.settings == settings and slot.process.is_alive()]
        for slot in early:
            if slot not in taken:
                slot.end(now=True)
        return taken

    def close(self) -> None:
        """End the workers :meth:`prepare` started that no run took."""
        early, self._early = self._early, []
        for slot in early:
            slot.end(now=False)

    def run(self, settings: CampaignSettings, units: Iterable[Unit], should_stop: Callable[[], bool]) -> Iterator[EpisodeRow | None]:
        with single_threaded_workers():
            yield from self._run(settings, units, should_stop, None)

    def run_one(self, settings: CampaignSettings, unit: Unit, rrd: str | Path | None = None) -> EpisodeRow:
        """Run one unit on a fresh worker process (with its recording to ``rrd``), and return its row.

        If the worker dies, the row is an error row saying so (the unit is run again up to
        ``max_retries`` times first); the caller's process is never at risk.
        """
        with single_threaded_workers():
            for row in self._run(settings, [unit], lambda: False, None if rrd is None else str(rrd)):
                if row is not None:
                    return row
        raise AssertionError("the pool ended without a row")  # pragma: no cover

    def _run(
        self, settings: CampaignSettings, units: Iterable[Unit], should_stop: Callable[[], bool], rrd: str | None,
    ) -> Iterator[EpisodeRow | None]:
        """The rows as workers finish them (``None`` when none finished within :data:`POLL_SECONDS`), until the
        units are done or ``should_stop()``; every worker is ended on the way out (at once if stopped or busy)."""
        pool = _Pool(multiprocessing.get_context("spawn"), settings, units, self._workers, self.max_retries, rrd)
        pool.slots = self._take_early(settings)
        stopped = False
        try:
            while True:
                if should_stop():
                    stopped = True
                    return
                pool.hand_out()
                busy = [s for s in pool.slots if s.unit is not None]
                if not busy:
                    return
                ready = wait([s.conn for s in busy] + [s.process.sentinel for s in busy], timeout=POLL_SECONDS)
                if not ready:
                    yield None
                    continue
                for slot in busy:
                    if slot.conn in ready or slot.process.sentinel in ready:
                        row = pool.collect(slot)
                        if row is not None:
                            yield row
        finally:
            for slot in pool.slots:
                slot.end(now=stopped or slot.unit is not None)


class _Pool:
    """The driver's bookkeeping for one run: the worker slots, the units not yet handed out, and the units to run
    again (each on a fresh worker) after their worker died or gave a suspect error row.

    Args:
        ctx: The ``spawn`` multiprocessing context the workers are started from.
        size: Workers at most.
        max_retries: Deaths of its worker a unit is run again after (then it is an error row).
        rrd: Recording path sent with every unit (``run_one``), or ``None``.
    """

    def __init__(
        self, ctx: Any, settings: CampaignSettings, units: Iterable[Unit], size: int, max_retries: int, rrd: str | None,
    ) -> None:
        self.ctx, self.settings, self.size, self.max_retries, self.rrd = ctx, settings, size, max_retries, rrd
        self.todo = iter(units)
        self.exhausted = False
        self.retry: deque[Unit] = deque()  # units to run again, each on a fresh worker
        self.deaths: dict[Unit, list[str]] = {}  # unit -> how each worker that held it died
        self.rerun: set[Unit] = set()  # units whose suspect error row is being run once more
        self.slots: list[_Slot] = []

    def hand_out(self) -> None:
        """Give every idle worker a unit: a retry only to a fresh worker (a spent idle one is replaced by one)."""
        for i in range(self.size):
            if i < len(self.slots) and self.slots[i].unit is not None:
                continue
            if self.retry:
                self._fresh_slot(i).send(self.retry.popleft(), self.rrd)
                continue
            unit = self._next_unit()
            if unit is not None:
                self._slot(i).send(unit, self.rrd)

    def _next_unit(self) -> Unit | None:
        """The next unit not yet handed out, or ``None`` once there are no more."""
        if self.exhausted:
            return None
        unit = next(self.todo, None)
        if unit is None:
            self.exhausted = True
        return unit

    def _slot(self, i: int) -> _Slot:
        """Slot ``i``, started if there is none yet (slots are filled in order, so ``i`` is then the next one)."""
        if i >= len(self.slots):
            self.slots.append(_Slot(self.ctx, self.settings))
        return self.slots[i]

    def _fresh_slot(self, i: int) -> _Slot:
        """Slot ``i`` as a worker that has run nothing yet: a spent idle one is ended and replaced."""
        if i < len(self.slots) and not self.slots[i].fresh:
            self.slots[i].end(now=False)
            self.slots[i] = _Slot(self.ctx, self.settings)
        return self._slot(i)

    def collect(self, slot: _Slot) -> EpisodeRow | None:
        """The row of a ``slot`` whose worker answered or died, or ``None`` if its unit is to run again instead."""
        unit = slot.unit
        assert unit is not None
        result = slot.receive()
        if result is None:  # the worker died holding this unit
            return self._worker_died(slot, unit)
        row, suspect = result
        was_fresh = slot.ran == 0
        slot.unit = None
        slot.ran += 1
        if row.status == "error" and suspect and not was_fresh and unit not in self.rerun:
            self.rerun.add(unit)  # maybe the worker's state, not the unit: once more on a fresh worker
            self.retry.append(unit)
            return None
        return row

    def _worker_died(self, slot: _Slot, unit: Unit) -> EpisodeRow | None:
        """Remove the dead worker of ``slot``; ``unit`` runs again, or is an error row once it has killed too many."""
        self.deaths.setdefault(unit, []).append(slot.death())
        slot.end(now=True)
        self.slots.remove(slot)  # the hand-out starts a fresh one when there is work
        if len(self.deaths[unit]) > self.max_retries:
            return _died(self.settings, unit, self.deaths[unit])
        self.retry.append(unit)
        return None


def _died(settings: CampaignSettings, unit: Unit, causes: list[str]) -> EpisodeRow:
    seed = settings.episode_seed(unit[0])
    if len(causes) == 1:
        message = f"the worker process died while running this unit ({causes[0]})"
    else:
        message = (
            f"the worker process died {len(causes)} times while running this unit, the last {len(causes) - 1} on a fresh "
            f"worker ({causes[0] + ' each time' if len(set(causes)) == 1 else '; '.join(causes)})"
        )
    return EpisodeRow.failed(unit[0], unit[1], seed.entropy, seed.spawn_key, message)  # type: ignore[arg-type]


class single_threaded_workers:
    """Set :data:`SINGLE_THREAD_ENV` (where unset) while workers are spawned, so they inherit it."""

    def __enter__(self) -> None:
        self.saved = {k: os.environ.get(k) for k in SINGLE_THREAD_ENV}
        for key, value in SINGLE_THREAD_ENV.items():
            os.environ.setdefault(key, value)

    def __exit__(self, *exc: object) -> None:
        for key, old in self.saved.items():
            if old is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = old
