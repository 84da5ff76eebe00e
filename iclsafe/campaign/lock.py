"""One writer per results file: an exclusive lock next to it, with the owner's pid and host.

The lock is ``FILE.parquet.lock`` held with ``flock(LOCK_EX | LOCK_NB)``: the kernel releases it
when its owner exits, however it exits (SIGKILL and power loss included), so a lock file left by
a dead owner is stale by construction and the next campaign takes it over (and says so). While
it is held, a second campaign on the same file, with the same settings or not, refuses at once
with one line naming the owner, and touches nothing. The file holds ``{"pid", "host",
"started", "command"}`` for that message; it is removed when its owner ends normally.
"""

from __future__ import annotations

import json
import os
import socket
import sys
import time
from pathlib import Path
from typing import Any

from ..exceptions import ConfigurationError

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX
    fcntl = None  # type: ignore[assignment]


def lock_path(results: Path) -> Path:
    """The lock file of the results file ``results`` (its real path)."""
    return results.with_name(results.name + ".lock")


def _owner(text: str) -> dict[str, Any]:
    try:
        data = json.loads(text)
    except ValueError:
        return {}
    return data if isinstance(data, dict) else {}


def describe_owner(owner: dict[str, Any]) -> str:
    """``pid 123 on host h since 2026-01-01 12:00:00`` (what is known of it)."""
    parts = []
    if "pid" in owner:
        parts.append(f"pid {owner['pid']}")
    if "host" in owner:
        parts.append(f"on host {owner['host']}")
    if "started" in owner:
        parts.append(f"since {time.strftime('%Y-%m-%d %H:%M:%S', time.localtime(float(owner['started'])))}")
    return " ".join(parts) or "owner unknown"


class WriterLock:
    """The exclusive lock of one results file (a context manager; :meth:`acquire` / :meth:`release`).

    Args:
        results: The results file's real path (symlinks resolved).
        shown: How to name the results file in messages (the path the user gave).
    """

    def __init__(self, results: Path, shown: str | None = None) -> None:
        self.path = lock_path(results)
        self.shown = shown or str(results)
        self._fd: int | None = None
        self.stale: dict[str, Any] | None = None
        """The owner recorded in a stale lock file this lock took over, if any."""

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> "WriterLock":
        """Take the lock or raise.

        Raises:
            ConfigurationError: Another process holds it (names its pid and host), or the lock
                file cannot be created.
        """
        if self._fd is not None:
            return self
        while True:
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o644)
            except OSError as err:
                raise ConfigurationError(
                    f"cannot create the lock file {str(self.path)!r} of the results {self.shown!r} ({err.strerror or err})"
                ) from None
            try:
                if fcntl is not None:
                    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                owner = _owner(os.pread(fd, 4096, 0).decode(errors="replace"))
                os.close(fd)
                raise ConfigurationError(
                    f"results file {self.shown!r} is being written by another campaign ({describe_owner(owner)}; "
                    f"lock {str(self.path)!r}); wait for it to end, or choose another --results"
                ) from None
            # The file may have been removed (and recreated) by its previous owner between our open
            # and our lock: then we hold the lock of a file nobody else sees. Try again.
            try:
                same = os.path.samestat(os.fstat(fd), os.stat(self.path))
            except FileNotFoundError:
                same = False
            if not same:
                os.close(fd)
                continue
            previous = _owner(os.pread(fd, 4096, 0).decode(errors="replace"))
            self.stale = previous or None
            record = {"pid": os.getpid(), "host": socket.gethostname(), "started": time.time(), "command": " ".join(sys.argv)[:500]}
            try:
                os.ftruncate(fd, 0)
                os.pwrite(fd, json.dumps(record).encode(), 0)
            except OSError:
                pass  # a full disk: the lock holds all the same, only the owner's name is missing
            self._fd = fd
            return self

    def release(self) -> None:
        """Remove the lock file and release the lock (idempotent)."""
        if self._fd is None:
            return
        try:
            self.path.unlink(missing_ok=True)
        except OSError:
            pass  # a read-only or vanished directory: the kernel still releases the lock below
        finally:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "WriterLock":
        return self.acquire()

    def __exit__(self, *exc: object) -> None:
        self.release()
