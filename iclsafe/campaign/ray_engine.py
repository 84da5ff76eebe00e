"""Ray: the units in batches, as tasks on a local Ray or an existing cluster (``pip install 'iclsafe[ray]'``).

- A batch whose task fails (its worker died) costs no row: its units are run again one per task,
  each on a fresh worker (``max_calls=1``); a unit is an error row only when it has failed
  ``max_retries + 1`` times that way. An error row from an unexpected exception is likewise run
  once more on a fresh worker before it is kept.
- Only a few batches are in flight at a time, taken lazily from the units, so the driver's memory
  does not grow with the campaign.
- A local Ray started here ends with the driver, however the driver ends: its processes start with
  SIGINT blocked (a Ctrl-C to the terminal reaches the driver, which stops the campaign and Ray
  itself), and a small reaper process, in a session of its own, kills every process Ray started
  when the driver's pipe to it closes (a SIGKILL of the driver included).
- ``address``: the cluster is probed first (a TCP connection within ``connect_timeout``), and a
  connection that still does not come up in that time ends the command with one line.
"""

from __future__ import annotations

import logging
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Sequence
from itertools import islice
from typing import Any

from ..exceptions import ConfigurationError
from .engine import Engine
from .local_engine import capped_workers, check_workers
from .row import EpisodeRow
from .settings import CampaignSettings
from .units import Unit

POLL_SECONDS = 0.2
CONNECT_TIMEOUT = 15.0
"""Seconds a Ray cluster given by ``--address`` has to answer."""

_REAPER = r"""
import os, signal, sys
signal.signal(signal.SIGINT, signal.SIG_IGN)
def started(pid):
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            data = f.read()
        return data[data.rindex(b")") + 2:].split()[19]
    except (OSError, ValueError, IndexError):
        return None
known = {}
for line in sys.stdin.buffer:
    words = line.split()
    if words == [b"done"]:
        break
    if len(words) == 2 and words[0].isdigit():
        known[int(words[0])] = words[1]
for pid, when in known.items():
    if started(pid) == when:
        try:
            os.kill(pid, signal.SIGKILL)
        except OSError:
            pass
"""
"""The reaper: reads ``pid start-time`` lines until ``done`` or end of input (its driver is gone), then
SIGKILLs each of those processes that still runs (the start time guards against a reused pid)."""


def run_units_task(settings: CampaignSettings, units: list[Unit]) -> list[tuple[EpisodeRow, bool]]:
    """The Ray task: :func:`~iclsafe.campaign.worker.run_units_checked`, imported on the worker (not in the driver)."""
    from .worker import run_units_checked

    return run_units_checked(settings, units)


def _start_time(pid: int) -> bytes | None:
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            data = f.read()
        return data[data.rindex(b")") + 2:].split()[19]
    except (OSError, ValueError, IndexError):
        return None


class _Reaper:
    """Kills the processes a local Ray started when the driver ends (normally or not); Linux only."""

    def __init__(self) -> None:
        self.proc: subprocess.Popen[bytes] | None = None
        self.sent: set[int] = set()
        self.last = 0.0
        self.roots: list[Any] | None = None  # the children Ray started (psutil processes)
        if not os.path.isdir("/proc/self"):
            return
        import psutil

        self.before = {p.pid for p in psutil.Process().children()}  # ours already: never Ray's
        self.proc = subprocess.Popen(
            [sys.executable, "-S", "-c", _REAPER], stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL, start_new_session=True, close_fds=True,
        )

    def register(self, force: bool = False) -> None:
        """Tell the reaper about Ray's processes: the children this process gained in ``ray.init`` (the
        first call, right after it) and their descendants (at most once a second unless ``force``)."""
        if self.proc is None or self.proc.stdin is None or (not force and time.monotonic() - self.last < 1.0):
            return
        self.last = time.monotonic()
        processes = self._ray_processes(self.proc.pid)
        if processes is None:
            return
        lines = self._unsent(processes, self.proc.pid)
        if lines:
            try:
                self.proc.stdin.write(b"".join(lines))
                self.proc.stdin.flush()
            except OSError:
                pass

    def _ray_processes(self, reaper: int) -> list[Any] | None:
        """Ray's processes now (psutil processes): the children this process gained in ``ray.init`` (taken on the first
        call, right after it; the reaper, pid ``reaper``, left out) and their descendants; ``None`` if psutil cannot tell."""
        import psutil

        try:
            if self.roots is None:  # the first call, right after ray.init: its new children are Ray's
                self.roots = [p for p in psutil.Process().children() if p.pid not in self.before and p.pid != reaper]
            processes = list(self.roots)
            for root in self.roots:
                try:
                    processes.extend(root.children(recursive=True))
                except psutil.Error:
                    pass
        except psutil.Error:
            return None
        return processes

    def _unsent(self, processes: list[Any], reaper: int) -> list[bytes]:
        """The reaper's ``pid start-time`` lines for the ``processes`` not sent to it yet (now marked as sent)."""
        lines = []
        for process in processes:
            if process.pid == reaper or process.pid in self.sent:
                continue
            when = _start_time(process.pid)
            if when is not None:
                lines.append(b"%d %s\n" % (process.pid, when))
                self.sent.add(process.pid)
        return lines

    def reap(self) -> None:
        """Kill what is left of the registered processes now, and end the reaper."""
        if self.proc is None:
            return
        try:
            if self.proc.stdin is not None:
                self.proc.stdin.close()  # end of input: the reaper kills what is left
        except OSError:
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        self.proc = None


def _probe(address: str, timeout: float) -> None:
    """Refuse an address nothing answers at, within ``timeout`` (one line)."""
    if address == "auto":
        return
    rest = address.split("://", 1)[1] if "://" in address else address
    host, sep, port_text = rest.rpartition(":")
    if not sep:
        host, port_text = rest, "6379" if "://" not in address else "10001"
    try:
        port = int(port_text)
    except ValueError:
        raise ConfigurationError(
            f"--address {address!r} has no valid port; give host:port (the head's GCS, default 6379), ray://host:10001 or auto"
        ) from None
    try:
        with socket.create_connection((host.strip("[]") or "127.0.0.1", port), timeout=timeout):
            pass
    except OSError as err:
        cause = "timed out" if isinstance(err, TimeoutError | socket.timeout) else (err.strerror or str(err))
        raise ConfigurationError(
            f"no Ray cluster answers at --address {address!r} ({cause} within {timeout:g} s); check the address "
            "(host:port of the head's GCS, ray://host:10001, or auto for the cluster started on this machine)"
        ) from None


class RayEngine(Engine):
    """Batches of units as Ray tasks, collected with ``ray.wait`` as they finish (see the module docstring).

    Every node must have iclsafe (and a ``module:factory`` scenario's module) importable.

    Args:
        workers: CPUs of a local Ray started here (default: every core; more is capped); ignored with ``address``.
        address: An existing cluster's address (``auto``, ``ray://host:10001``, ``host:6379``); ``None``
            starts a local Ray for the campaign and stops it at the end.
        batch_size: Units per task (default: about four tasks per CPU, at most 16 units each, so
            each task is long enough for Ray and the load still balances).
        max_retries: Times a unit is run again, alone on a fresh worker, after a task holding it failed.
        connect_timeout: Seconds ``address`` has to answer.
    """

    name = "ray"

    def __init__(
        self, workers: int | None = None, address: str | None = None, batch_size: int | None = None, max_retries: int = 2,
        connect_timeout: float = CONNECT_TIMEOUT,
    ) -> None:
        try:
            import ray  # noqa: F401
        except ImportError:
            raise ConfigurationError("--engine ray needs Ray: pip install 'iclsafe[ray]'") from None
        check_workers(workers)
        self.notes: list[str] = []
        if address is None:
            self._workers, note = capped_workers(workers)
            if note:
                self.notes.append(note)
        else:
            self._workers = workers or 1
            if workers is not None:
                self.notes.append(f"--workers {workers} is ignored with --address: the cluster's CPUs run the tasks")
        self.address = address
        self.batch_size = batch_size
        self.max_retries = max_retries
        self.connect_timeout = connect_timeout
        self._cpus = self._workers
        self._started_here = False
        self._reaper: _Reaper | None = None

    @property
    def workers(self) -> int:
        return self._cpus

    # ------------------------------------------------------------------ set-up
    def prepare(self, settings: CampaignSettings) -> None:
        """Probe ``address`` now, before the caller's scenario check (whose first compile of the kernels can take
        minutes): an address nothing answers at is refused at once, in one line."""
        if self.address is not None:
            _probe(self.address, self.connect_timeout)

    def start(self) -> None:
        """Start a local Ray, or connect to ``address``; one line and no traceback if that fails."""
        import ray

        if ray.is_initialized():
            return
        kwargs: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.WARNING, "log_to_driver": False}
        main = threading.current_thread() is threading.main_thread()
        saved = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)} if main else {}
        mask: set[Any] | None = None
        try:
            if self.address is not None:
                _probe(self.address, self.connect_timeout)
                what = f"the Ray cluster at --address {self.address!r} did not finish connecting"
                with _quiet_stderr() as real_stderr, _deadline(self.connect_timeout, what, real_stderr):
                    ray.init(address=self.address, **kwargs)
            else:
                self._reaper = _Reaper()
                # Ray's processes inherit a blocked SIGINT: a Ctrl-C to the terminal's process group
                # reaches only the driver (which gets it once unblocked below, so it is not lost).
                mask = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
                ray.init(num_cpus=self._workers, **kwargs)
                self._started_here = True
                if self._reaper is not None:
                    self._reaper.register(force=True)
        except ConfigurationError:
            self.close()
            raise
        except Exception as err:  # noqa: BLE001 - Ray's own errors, as one line
            self.close()
            where = f"the Ray cluster at --address {self.address!r}" if self.address is not None else "a local Ray"
            raise ConfigurationError(f"cannot start or reach {where}: {type(err).__name__}: {' '.join(str(err).split())}") from None
        finally:
            for s, handler in saved.items():  # Ray's own SIGTERM handler would exit with a crash message
                signal.signal(s, handler)
            if mask is not None:
                signal.pthread_sigmask(signal.SIG_SETMASK, mask)
        self._cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))

    def close(self) -> None:
        """Stop a local Ray started here (and every process it started), or disconnect."""
        import ray

        try:
            if ray.is_initialized() and (self._started_here or self.address is not None):
                ray.shutdown()
        finally:
            self._started_here = False
            if self._reaper is not None:
                self._reaper.reap()
                self._reaper = None

    # ------------------------------------------------------------------ running
    def run(self, settings: CampaignSettings, units: Iterable[Unit], should_stop: Callable[[], bool]) -> Iterator[EpisodeRow | None]:
        self.start()
        try:
            yield from self._run(settings, units, should_stop)
        finally:
            self.close()

    def _run(self, settings: CampaignSettings, units: Iterable[Unit], should_stop: Callable[[], bool]) -> Iterator[EpisodeRow | None]:
        """The rows as tasks finish (``None`` when none finished within :data:`POLL_SECONDS`), until the units are
        done or ``should_stop()``; the tasks still in flight are cancelled on the way out."""
        import ray

        tasks = _Tasks(settings, units, self._batch_size(units), 4 * self._cpus, self.max_retries)
        try:
            while True:
                if should_stop():
                    return
                tasks.submit()
                if not tasks.pending:
                    return
                if self._reaper is not None:
                    self._reaper.register()
                ready, _ = ray.wait(list(tasks.pending), num_returns=1, timeout=POLL_SECONDS)
                if not ready:
                    yield None
                    continue
                for ref in ready:
                    yield from tasks.finished(ref)
        finally:
            tasks.cancel()

    def _batch_size(self, units: Iterable[Unit]) -> int:
        """Units per task: ``batch_size``, else about four tasks per CPU of at most 16 units each (16 when ``units``
        has no length)."""
        count = len(units) if hasattr(units, "__len__") else 16 * 4 * self._cpus  # type: ignore[arg-type]
        return self.batch_size or max(1, min(16, math.ceil(count / (4 * self._cpus))))


class _Tasks:
    """The Ray tasks of one run: the units not yet sent (taken lazily, in batches), the units to run again alone
    on a fresh worker, and the tasks in flight (at most ``in_flight``).

    Args:
        batch_size: Units per batch task.
        max_retries: Failed tasks of its own (alone on a fresh worker) after which a unit is an error row.
    """

    def __init__(
        self, settings: CampaignSettings, units: Iterable[Unit], batch_size: int, in_flight: int, max_retries: int,
    ) -> None:
        import ray

        self.settings, self.batch_size, self.in_flight, self.max_retries = settings, batch_size, in_flight, max_retries
        self.batch_task = ray.remote(num_cpus=1, max_retries=0)(run_units_task)
        self.single_task = ray.remote(num_cpus=1, max_retries=0, max_calls=1)(run_units_task)  # a fresh worker each
        self.todo = iter(units)
        self.exhausted = False
        self.singles: deque[Unit] = deque()  # units to run again, one per task
        self.failures: dict[Unit, list[str]] = {}  # unit -> why each task that held it alone failed
        self.rerun: set[Unit] = set()  # units whose suspect error row is being run once more
        self.pending: dict[Any, tuple[list[Unit], bool]] = {}  # task -> (its units, whether it is a single task)

    def submit(self) -> None:
        """Start tasks until ``in_flight`` are in flight: the units to run again first (one per task), then batches."""
        while len(self.pending) < self.in_flight and (self.singles or not self.exhausted):
            if self.singles:
                unit = self.singles.popleft()
                self.pending[self.single_task.remote(self.settings, [unit])] = ([unit], True)
                continue
            batch = list(islice(self.todo, self.batch_size))
            if not batch:
                self.exhausted = True
                break
            self.pending[self.batch_task.remote(self.settings, batch)] = (batch, False)

    def finished(self, ref: Any) -> Iterator[EpisodeRow]:
        """The rows kept from the finished task ``ref``; its units to run again are queued instead."""
        import ray

        batch, single = self.pending.pop(ref)
        try:
            results: Sequence[tuple[EpisodeRow, bool]] = ray.get(ref)
        except Exception as err:  # noqa: BLE001 - the task failed (its worker died): its units run again
            yield from self._failed(batch, single, f"{type(err).__name__}: {' '.join(str(err).split())[:300]}")
            return
        for unit, (row, suspect) in zip(batch, results):
            if row.status == "error" and suspect and not single and unit not in self.rerun:
                self.rerun.add(unit)  # maybe the worker's state, not the unit: once more on a fresh worker
                self.singles.append(unit)
                continue
            yield row

    def _failed(self, batch: list[Unit], single: bool, cause: str) -> Iterator[EpisodeRow]:
        """After the task holding ``batch`` failed with ``cause``: an error row for each unit that has now failed
        ``max_retries + 1`` times alone on a fresh worker; the others run again, alone."""
        for unit in batch:
            if single:
                self.failures.setdefault(unit, []).append(cause)
            if len(self.failures.get(unit, [])) > self.max_retries:
                yield _lost(self.settings, unit, self.failures[unit])
            else:
                self.singles.append(unit)

    def cancel(self) -> None:
        """Cancel the tasks still in flight (``force``: their workers are killed)."""
        import ray

        for ref in self.pending:
            try:
                ray.cancel(ref, force=True)
            except Exception:  # noqa: BLE001 - already finished or gone
                pass


class _quiet_stderr:
    """Hold what is written to file descriptor 2 in the block (Ray's native client logs every failed
    connection attempt there) and write it out afterwards only if the block succeeded. Yields the real
    stderr's descriptor."""

    def __enter__(self) -> int:
        import tempfile

        sys.stderr.flush()
        self.real = os.dup(2)
        self.held = tempfile.TemporaryFile()
        os.dup2(self.held.fileno(), 2)
        return self.real

    def __exit__(self, kind: object, *exc: object) -> None:
        sys.stderr.flush()
        os.dup2(self.real, 2)
        os.close(self.real)
        if kind is None:
            self.held.seek(0)
            text = self.held.read()
            if text:
                os.write(2, text)
        self.held.close()


class _deadline:
    """End the process with one line if the block has not finished in ``seconds`` (a call that cannot be
    interrupted, e.g. Ray's connection to a GCS that never answers). Used before anything is written."""

    def __init__(self, seconds: float, what: str, stderr: int = 2) -> None:
        self.seconds, self.what, self.stderr = seconds, what, stderr
        self.done = threading.Event()

    def __enter__(self) -> None:
        def watch() -> None:
            if not self.done.wait(self.seconds):
                os.write(self.stderr, f"iclsafe campaign: error: {self.what} within {self.seconds:g} s; check the address\n".encode())
                os._exit(2)

        threading.Thread(target=watch, name="iclsafe-connect-deadline", daemon=True).start()

    def __exit__(self, *exc: object) -> None:
        self.done.set()


def _lost(settings: CampaignSettings, unit: Unit, causes: list[str]) -> EpisodeRow:
    seed = settings.episode_seed(unit[0])
    return EpisodeRow.failed(
        unit[0], unit[1], seed.entropy, seed.spawn_key,  # type: ignore[arg-type]
        f"the ray task running this unit alone on a fresh worker failed {len(causes)} times ({causes[-1]})",
    )
