"""The checks that need the scenario itself, before anything is written: it resolves, draws and builds, and its
runs and bookkeeping fit (:mod:`iclsafe.campaign.sizes`).

They load the whole simulation stack (MuJoCo, Numba kernels, the QP solvers, Rerun: ~250 MB), which
the campaign driver otherwise never needs: its work is bookkeeping and Parquet. So the checks run in
a fresh process that exits when they are done, and the driver stays small (benchmarks/campaign_memory.py).
A caller that has loaded the stack already (a Python program, the tests) runs them in-process instead.
"""

from __future__ import annotations

import errno
import math
import multiprocessing
import os
import signal
import sys
import time
from collections.abc import Callable
from multiprocessing.connection import Connection, wait
from typing import Any

from ..exceptions import ConfigurationError, IclSafeError
from .local_engine import die_with_parent, end_group, single_threaded_workers
from .settings import CampaignSettings
from ..resources import address_space_limit, available_memory, size_text

HEAVY = "iclsafe.scenarios"
"""A module whose presence in ``sys.modules`` means the simulation stack is loaded here already."""


CHECK_TIMEOUT = 600.0
"""Seconds the check may take by default (``--check-timeout``): importing the scenario's module, compiling the
kernels on a cold cache and drawing episode 0 take well under a minute; a factory that never returns is ended."""

_OUT_OF_MEMORY = ("could not allocate memory", "cannot allocate memory", "out of memory", "failed to map segment")
"""What MuJoCo, the C library, LLVM and the dynamic loader say when an allocation fails."""


def run_checks(
    settings: CampaignSettings, runs_at_once: int, *, rrd: str | None = None, bookkeeping: bool = True,
) -> dict[str, Any]:
    """The checks themselves (in whichever process): the scenario resolves, episode 0 draws and builds,
    ``--duration`` (and, with ``bookkeeping``, ``--episodes``) fit; with ``rrd``, a run's recording fits the
    free disk there. Returns ``{"steps": steps per run}``.

    Raises:
        ConfigurationError: One line naming the bad value and what is valid.
    """
    from .registry import resolve
    from .sizes import check_duration, check_episodes

    randomizer = resolve(settings.scenario)
    first = randomizer.draw(0, settings.episode_seed(0), settings.randomize_gain)
    probe = randomizer.build(first, settings.modes[0], settings.solver)
    steps = check_duration(settings, probe, runs_at_once)
    if rrd is not None:
        probe.check_size(settings.duration, rrd=rrd, name="--duration")
    if bookkeeping:
        check_episodes(settings, first)
    return {"steps": steps}


def out_of_memory(err: BaseException) -> bool:
    """Whether ``err`` says an allocation failed (a memory limit, not the scenario)."""
    if isinstance(err, MemoryError):
        return True
    if isinstance(err, OSError) and err.errno == errno.ENOMEM:
        return True
    text = str(err).lower()
    return any(needle in text for needle in _OUT_OF_MEMORY)


def memory_limits() -> str:
    """This process's memory limit and the memory available, for a message (``""`` if neither is known)."""
    parts = []
    limit = address_space_limit()
    if limit is not None:
        parts.append(f"its address space is limited to {size_text(limit)} (ulimit -v)")
    have = available_memory()
    if have is not None:
        parts.append(f"{size_text(have)} of memory is available")
    return "; ".join(parts)


def _out_of_memory_message(settings: CampaignSettings, cause: str) -> str:
    limits = memory_limits()
    return (
        f"the check of scenario {settings.scenario!r} ran out of memory ({cause}){'; ' + limits if limits else ''}: "
        "a limit of this machine or process, not a fault of the scenario; raise the limit or free memory, then run again"
    )


def _child(conn: Connection, parent: int, settings: CampaignSettings, runs_at_once: int, options: dict[str, Any]) -> None:
    die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the driver decides what a Ctrl-C means
    try:
        result: tuple[str, Any] = ("ok", run_checks(settings, runs_at_once, **options))
    except Exception as err:  # noqa: BLE001 - a user's scenario may raise anything: one line
        text = " ".join(str(err).split())
        if out_of_memory(err):
            result = ("error", _out_of_memory_message(settings, f"{type(err).__name__}: {text}"))
        elif isinstance(err, IclSafeError):
            result = ("error", text)
        else:
            result = ("error", f"scenario {settings.scenario!r} could not be checked: {type(err).__name__}: {text}")
    conn.send(result)


def check_scenario(
    settings: CampaignSettings, runs_at_once: int, should_stop: Callable[[], bool] = lambda: False, *,
    timeout: float = CHECK_TIMEOUT, rrd: str | None = None, bookkeeping: bool = True,
) -> dict[str, Any] | None:
    """:func:`run_checks`, in a fresh process unless the stack is loaded here already.

    Returns ``None`` if ``should_stop()`` became true first (the check process is ended).

    Args:
        timeout: Seconds the check process may take (``--check-timeout``); then it is ended (not in-process).
        rrd, bookkeeping: As for :func:`run_checks`.

    Raises:
        ConfigurationError: A check failed (its one line), the check process died, ran out of memory or
            took longer than ``timeout``.
    """
    if isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not math.isfinite(timeout) or timeout <= 0:
        raise ConfigurationError(f"--check-timeout must be a positive, finite number of seconds, got {timeout!r}")
    options = {"rrd": rrd, "bookkeeping": bookkeeping}
    if HEAVY in sys.modules:
        return run_checks(settings, runs_at_once, **options)  # type: ignore[arg-type]
    ctx = multiprocessing.get_context("spawn")
    mine, theirs = ctx.Pipe(duplex=False)
    process = ctx.Process(
        target=_child, args=(theirs, os.getpid(), settings, runs_at_once, options), daemon=True, name="iclsafe-check",
    )
    deadline = time.monotonic() + timeout
    with single_threaded_workers():
        process.start()
    theirs.close()
    try:
        kind, value = _answer(mine, process, should_stop, deadline)
    finally:
        mine.close()
        if process.is_alive():
            end_group(process)
        process.join(timeout=5)
    if kind == "ok":
        return value  # type: ignore[no-any-return]
    if kind == "stopped":
        return None
    if kind == "error":
        raise ConfigurationError(value)
    if kind == "late":
        raise ConfigurationError(
            f"the check of scenario {settings.scenario!r} (importing it, drawing and building episode 0) did not "
            f"finish within --check-timeout {timeout:g} s and was ended; a factory that never returns? "
            "Give a longer --check-timeout if it only needs more time"
        )
    capped = "; it may have run out of memory: " + memory_limits() if address_space_limit() is not None else ""
    raise ConfigurationError(
        f"the process checking scenario {settings.scenario!r} (drawing and building episode 0) died "
        f"(exit status {process.exitcode}){capped}; run one episode of it alone to see why"
    )


def _answer(conn: Connection, process: Any, should_stop: Callable[[], bool], deadline: float) -> tuple[str, Any]:
    """What the check process says: ``("ok", result)``, ``("error", line)``, ``("died", None)``, or ``("stopped", None)``
    / ``("late", None)`` when ``should_stop()`` or the deadline came first."""
    while True:
        if should_stop():
            return "stopped", None
        if time.monotonic() > deadline:
            return "late", None
        ready = wait([conn, process.sentinel], timeout=0.1)
        if conn in ready:
            try:
                return conn.recv()  # type: ignore[no-any-return]
            except (EOFError, OSError):
                return "died", None
        if process.sentinel in ready:
            process.join(timeout=5)
            return "died", None
