"""SIGINT and SIGTERM as a request to stop, for the closed loop and the campaign driver alike.

Standard library only, so the campaign driver (which never loads the simulation stack) and the
loop share one handler.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any, Protocol, TypeVar


class Stoppable(Protocol):
    """What the handler needs of a stop request."""

    reason: str | None
    finalising: bool

    def request(self, reason: str, signum: int | None = None) -> None: ...


S = TypeVar("S", bound=Stoppable)


@contextmanager
def stop_on_signals(stop: S, signums: Sequence[int] = (signal.SIGINT, signal.SIGTERM)) -> Iterator[S]:
    """While active, SIGINT and SIGTERM ask ``stop`` to end the work (``stop.request(name, signum)``)
    instead of killing the process.

    A second signal while the work still goes on raises ``KeyboardInterrupt`` (what is already
    written stays); while it finalises (``stop.finalising``), signals are only noted. The previous
    handlers are restored on exit. Outside the main thread this does nothing (Python delivers
    signals to the main thread only).
    """
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return

    def on_signal(signum: int, frame: Any) -> None:
        name = signal.Signals(signum).name
        if stop.reason is not None and not stop.finalising:
            raise KeyboardInterrupt(f"second stop request ({name})")
        stop.request(name, signum)

    previous = {s: signal.signal(s, on_signal) for s in signums}
    try:
        yield stop
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
