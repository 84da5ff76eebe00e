"""Signals that arrive while a command starts, before it can stop cleanly (imports, kernel loading, set-up).

:func:`install` (the first thing ``iclsafe`` does) makes SIGINT and SIGTERM only note themselves,
so a Ctrl-C during ``import numpy`` or the Numba kernels' loading does not end in Python's
traceback (``KeyboardInterrupt``, or ``ImportError: initialization failed``). The command then
takes the noted signal (:func:`take`) where it can act on it: a run that is about to start is
stopped at its first step and leaves its summary; before that, the command ends with one line
and exit status 130/143. A second signal during start-up ends the process at once with one line
(nothing has been written yet). :func:`started` marks the end of start-up: from then on, signals
outside a run's own handling are only noted (the command reports them when it ends).

This module imports nothing heavy, so it works before anything else is loaded.
"""

from __future__ import annotations

import os
import signal
import threading
from typing import Any

_noted: list[int] = []
_starting = False
_prog = "iclsafe"


def install(prog: str = "iclsafe") -> None:
    """Note SIGINT and SIGTERM from now on instead of dying (main thread only; elsewhere nothing happens)."""
    global _starting, _prog
    if threading.current_thread() is not threading.main_thread():
        return
    _prog, _starting = prog, True
    _noted.clear()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, _note)


def _note(signum: int, frame: Any) -> None:
    if _starting and _noted:
        name = signal.Signals(signum).name
        os.write(2, f"{_prog}: interrupted by {name} during start-up (a second signal); nothing was written\n".encode())
        os._exit(128 + signum)
    _noted.append(signum)


def started() -> None:
    """Start-up is over: a second signal no longer ends the process at once (files may be open)."""
    global _starting
    _starting = False


def take() -> int | None:
    """The first signal noted and not yet taken (its number), or ``None``."""
    return _noted.pop(0) if _noted else None


def pending() -> int | None:
    """The first signal noted, without taking it."""
    return _noted[0] if _noted else None


def name(signum: int) -> str:
    return signal.Signals(signum).name
