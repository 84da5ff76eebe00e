"""The checks that need the scenario itself, before anything is written: it resolves, draws and builds, and its
runs and bookkeeping fit (:mod:`iclsafe.campaign.sizes`).

They load the whole simulation stack (MuJoCo, Numba kernels, the QP solvers, Rerun: ~250 MB), which
the campaign driver otherwise never needs: its work is bookkeeping and Parquet. So the checks run in
a fresh process that exits when they are done, and the driver stays small (benchmarks/campaign_memory.py).
A caller that has loaded the stack already (a Python program, the tests) runs them in-process instead.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import sys
from collections.abc import Callable
from multiprocessing.connection import Connection, wait
from typing import Any

from ..exceptions import ConfigurationError, IclSafeError
from .local_engine import die_with_parent, end_group, single_threaded_workers
from .settings import CampaignSettings

HEAVY = "iclsafe.scenarios"
"""A module whose presence in ``sys.modules`` means the simulation stack is loaded here already."""


def run_checks(settings: CampaignSettings, runs_at_once: int) -> dict[str, Any]:
    """The checks themselves (in whichever process): the scenario resolves, episode 0 draws and builds,
    ``--duration`` and ``--episodes`` fit. Returns ``{"steps": steps per run}``.

    Raises:
        ConfigurationError: One line naming the bad value and what is valid.
    """
    from .registry import resolve
    from .sizes import check_duration, check_episodes

    randomizer = resolve(settings.scenario)
    first = randomizer.draw(0, settings.episode_seed(0), settings.randomize_gain)
    probe = randomizer.build(first, settings.modes[0], settings.solver)
    steps = check_duration(settings, probe, runs_at_once)
    check_episodes(settings, first)
    return {"steps": steps}


def _child(conn: Connection, parent: int, settings: CampaignSettings, runs_at_once: int) -> None:
    die_with_parent(parent)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the driver decides what a Ctrl-C means
    try:
        result: tuple[str, Any] = ("ok", run_checks(settings, runs_at_once))
    except IclSafeError as err:
        result = ("error", " ".join(str(err).split()))
    except Exception as err:  # noqa: BLE001 - a user's scenario may raise anything: one line
        result = ("error", f"scenario {settings.scenario!r} could not be checked: {type(err).__name__}: {' '.join(str(err).split())}")
    conn.send(result)


def check_scenario(
    settings: CampaignSettings, runs_at_once: int, should_stop: Callable[[], bool] = lambda: False,
) -> dict[str, Any] | None:
    """:func:`run_checks`, in a fresh process unless the stack is loaded here already.

    Returns ``None`` if ``should_stop()`` became true first (the check process is ended).

    Raises:
        ConfigurationError: A check failed (its one line), or the check process died.
    """
    if HEAVY in sys.modules:
        return run_checks(settings, runs_at_once)
    ctx = multiprocessing.get_context("spawn")
    mine, theirs = ctx.Pipe(duplex=False)
    process = ctx.Process(target=_child, args=(theirs, os.getpid(), settings, runs_at_once), daemon=True, name="iclsafe-check")
    with single_threaded_workers():
        process.start()
    theirs.close()
    try:
        while True:
            if should_stop():
                return None
            ready = wait([mine, process.sentinel], timeout=0.1)
            if mine in ready:
                try:
                    kind, value = mine.recv()
                except (EOFError, OSError):
                    kind, value = "died", None
            elif process.sentinel in ready:
                kind, value = "died", None
            else:
                continue
            if kind == "ok":
                return value  # type: ignore[no-any-return]
            if kind == "error":
                raise ConfigurationError(value)
            process.join(timeout=5)
            raise ConfigurationError(
                f"the process checking scenario {settings.scenario!r} (drawing and building episode 0) died "
                f"(exit status {process.exitcode}); run one episode of it alone to see why"
            )
    finally:
        mine.close()
        if process.is_alive():
            end_group(process)
        process.join(timeout=5)
