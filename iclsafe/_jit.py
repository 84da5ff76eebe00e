"""``jit``, the one decorator of iclsafe's compiled kernels, and the guard that keeps their disk cache true.

Every kernel is ``numba.njit(cache=True)``: compiled on first use and cached next to its source
(``__pycache__/*.nbi``, ``*.nbc``), so a second process starts warm. With ``NUMBA_DISABLE_JIT=1``
the same code runs as plain Python (the tests compare the two).

Numba invalidates a cached function when *its own* file changes, not when a function it calls
from another file does (numba issue #1833): the caller would keep running the old callee's
code. iclsafe's formulas live beside their classes (a barrier's in its module) and the row
kernels call them across files, so on import this module compares a stamp of the kernel sources
(every module of the package that uses :func:`jit`: path, size, modification time) with the
stamp stored beside the cache and, when a kernel source changed, was added or removed, deletes
every cached iclsafe kernel (they compile again on first use, ~15 s). Nothing is deleted when
the sources are as the cache saw them (the normal case), and nothing at all when the package
directory is read-only (an installed package whose sources do not change).
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from numba import njit

F = TypeVar("F", bound=Callable[..., Any])

_PACKAGE = Path(__file__).resolve().parent
_MARK = re.compile(r"^from \.+_jit import jit", re.MULTILINE)  # how a kernel module imports the decorator


def jit(function: F) -> F:
    """Compile ``function`` with Numba in nopython mode, cached on disk (see the module docstring)."""
    return njit(cache=True)(function)  # type: ignore[return-value]


def _uses_jit(path: Path) -> bool:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError:
        return False
    return _MARK.search(text) is not None


def _sources(package: Path, previous: dict[str, list[Any]]) -> dict[str, list[Any]]:
    """``{relative path: [size, mtime_ns, uses jit]}`` of the package's modules (read only where the stat changed)."""
    found: dict[str, list[Any]] = {}
    for path in package.rglob("*.py"):
        try:
            st = path.stat()
        except OSError:
            continue
        key = path.relative_to(package).as_posix()
        old = previous.get(key)
        if old is not None and old[0] == st.st_size and old[1] == st.st_mtime_ns:
            found[key] = old
        else:
            found[key] = [st.st_size, st.st_mtime_ns, _uses_jit(path)]
    return found


def _kernel_stamp(sources: dict[str, list[Any]]) -> dict[str, list[Any]]:
    return {key: entry for key, entry in sources.items() if entry[2]}


def _clear_cache(package: Path) -> None:
    for pattern in ("*.nbi", "*.nbc"):
        for cached in package.rglob(f"__pycache__/{pattern}"):
            try:
                cached.unlink()
            except OSError:
                pass


def guard_cache(package: Path = _PACKAGE) -> bool:
    """Delete the cached kernels under ``package`` if one of its kernel sources changed since they were cached.

    Returns ``True`` if it deleted them. The stamp is ``package/__pycache__/kernel_sources.json``.
    """
    if os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0") or not os.access(package, os.W_OK):
        return False
    stamp = package / "__pycache__" / "kernel_sources.json"
    try:
        previous = json.loads(stamp.read_text(encoding="utf-8"))
        if not isinstance(previous, dict):
            previous = {}
    except (OSError, ValueError):
        previous = {}
    sources = _sources(package, previous)
    if sources == previous:
        return False
    cleared = _kernel_stamp(sources) != _kernel_stamp(previous)
    if cleared:
        _clear_cache(package)
    try:
        stamp.parent.mkdir(exist_ok=True)
        temporary = stamp.with_name(f".{stamp.name}.{os.getpid()}")
        temporary.write_text(json.dumps(sources), encoding="utf-8")
        os.replace(temporary, stamp)
    except OSError:
        pass
    return cleared


guard_cache()
