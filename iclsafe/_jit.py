"""``jit``, the one decorator of iclsafe's compiled kernels, where their disk cache lives, and the guard that keeps it true.

Every kernel is ``numba.njit`` compiled on first use and cached on disk, so a second process
starts warm (~2 s instead of ~15-90 s). With ``NUMBA_DISABLE_JIT=1`` the same code runs as plain
Python (the tests compare the two), and nothing here touches the disk.

**Where the cache lives.** A Numba cache file is a pickle: loading one runs whatever it says, so
the cache must be somewhere no other user can write. Numba's own locators do not promise that: the
in-tree ``__pycache__`` is wherever the package is (another user's checkout, a shared install),
its user-wide fallback (``~/.cache/numba``) is created with the default mode and whoever owns it
is not checked (under ``sudo`` with the caller's ``HOME`` root would load the caller's files), and
when neither is writable -- a read-only install run by a user whose ``HOME`` is read-only or
missing -- the decorator raises ``RuntimeError: cannot cache function ...: no locator available``
at import, so the package did not start. iclsafe's kernels therefore use a locator of their own
(:class:`_Locator`) under one per-user directory, the first of these that is safe:

1. ``$NUMBA_CACHE_DIR`` if it is set (the user's choice, also for iclsafe; then only it);
2. ``$XDG_CACHE_HOME/iclsafe`` or ``~/.cache/iclsafe``;
3. ``<temporary directory>/iclsafe-<uid>``.

A directory is created with mode 0700 and is used only if it is yours, a real directory (not a
symbolic link), not writable by group or others, and every directory above it is yours or root's
and not writable by others unless sticky (``/tmp``) -- else another user could swap it for theirs
(:func:`unsafe_reason`). Inside it the cache of one installed package is ``iclsafe-<hash of the
package's path>/``, mirroring the package's folders. When no candidate is safe the kernels are
compiled without a disk cache, and one line on stderr says so and why (:data:`NOTICE`).
(Numba's ``NUMBA_CACHE_LOCATOR_CLASSES``, where it has it, replaces every locator list, this one
too: that is the user's explicit choice.)

**The guard.** Numba invalidates a cached function when *its own* file changes, not when a
function it calls from another file does (numba issue #1833): the caller would keep running the
old callee's code. iclsafe's formulas live beside their classes (a barrier's in its module) and
the row kernels call them across files, so on import this module compares a stamp of the kernel
sources (every module of the package that uses :func:`jit` or defines a Numba overload: path, size,
modification time) with the stamp stored in the package's cache directory and, when a kernel source changed, was added or
removed, deletes every cached iclsafe kernel there (they compile again on first use). Nothing is
deleted when the sources are as the cache saw them (the normal case). The guard runs for a
read-only install too: the cache is the user's, and an administrator may upgrade the package
under it. The stamp also holds this module's own file and the LLVM settings below, so a change
of either compiles the kernels again.

**Loading.** A kernel rebuilt from the cache leaves its linking bitcode unparsed until something links against it
(:mod:`iclsafe._numba_lazy`): 0.2-0.4 s of a warm start.

**LLVM settings.** By default Numba optimises at ``-O3`` with loop and SLP vectorisation, and
most of a first run's compile time is LLVM's passes over the kernels (and again over every
kernel that calls them). iclsafe's kernels work on vectors of 2-10 numbers, where vectorised
loops gain nothing, so they are compiled with the passes at ``-O1`` and no vectorisation
(:data:`OPTIMISATION_LEVEL`, :data:`VECTORISE`), set only while one of iclsafe's kernels
compiles and restored after (the user's own Numba code keeps Numba's settings). An environment
variable ``NUMBA_OPT``, ``NUMBA_LOOP_VECTORIZE`` or ``NUMBA_SLP_VECTORIZE`` is the user's choice
and is kept. The machine-code generator's level is Numba's (it is fixed when Numba starts).
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
import re
import stat
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal, TypeVar

from numba import njit
from numba.core import config as _numba_config
from numba.core.caching import CompileResultCacheImpl, FunctionCache, IndexDataCacheFile, _CacheLocator, _SourceFileBackedLocatorMixin

from . import _numba_lazy

F = TypeVar("F", bound=Callable[..., Any])

_PACKAGE = Path(__file__).resolve().parent
_MARK = re.compile(r"^from (\.+_jit import|numba\.extending import)", re.MULTILINE)  # a kernel module's imports
"""What makes a module a kernel source for the guard: an import from this module (``jit``, ``inline_jit``, in any
order) or from ``numba.extending`` at the start of a line."""
_DISABLED = os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0")


def _mode(st: os.stat_result) -> str:
    return f"mode {stat.S_IMODE(st.st_mode):04o}"


def _ancestors(path: Path) -> list[Path]:
    """The directories above ``path``, as written and with symbolic links resolved."""
    written = list(path.absolute().parents)
    resolved = list(Path(os.path.realpath(path.absolute().parent)).parents) + [Path(os.path.realpath(path.absolute().parent))]
    return list(dict.fromkeys(written + resolved))


def unsafe_reason(path: Path, uid: int | None = None) -> str | None:
    """Why the directory ``path`` must not hold files that user ``uid`` (you) loads and runs; ``None`` if it may.

    It may when it is a real directory of ``uid``'s, not writable by group or others, and no other user
    can rename or replace it or a directory above it: each of those is ``uid``'s or root's and not
    writable by others, unless it is sticky (as ``/tmp``: there only a file's owner may rename it).
    """
    uid = os.geteuid() if uid is None else uid
    try:
        st = os.lstat(path)
    except OSError as error:
        return f"cannot be read ({error.strerror})"
    if stat.S_ISLNK(st.st_mode):
        return "is a symbolic link"
    if not stat.S_ISDIR(st.st_mode):
        return "is not a directory"
    if st.st_uid != uid:
        return f"is owned by uid {st.st_uid}, not by you (uid {uid})"
    if st.st_mode & 0o022:
        return f"is writable by other users ({_mode(st)})"
    return _above_reason(path, uid)


def _above_reason(path: Path, uid: int, missing_ok: bool = False) -> str | None:
    """Why a directory above ``path`` lets another user than ``uid`` (or root) swap ``path`` for theirs; ``None`` if none does.

    With ``missing_ok`` a directory that does not exist yet (one the caller would create) is passed over.
    """
    for parent in _ancestors(path):
        try:
            st = os.lstat(parent)
        except FileNotFoundError:
            if missing_ok:
                continue
            return f"is inside {parent}, which does not exist"
        except OSError as error:
            return f"is inside {parent}, which cannot be read ({error.strerror})"
        if st.st_uid not in (uid, 0):
            return f"is inside {parent}, owned by uid {st.st_uid}"
        if stat.S_ISDIR(st.st_mode) and st.st_mode & 0o022 and not st.st_mode & stat.S_ISVTX:
            return f"is inside {parent}, writable by other users ({_mode(st)})"
    return None


def _shown(path: Path) -> str:
    home = os.environ.get("HOME")
    if home and home != "/" and str(path).startswith(home.rstrip("/") + "/"):
        return "~" + str(path)[len(home.rstrip("/")):]
    return str(path)


def _candidates() -> list[tuple[Path, Path | None]]:
    """The per-user cache directories to try, in order (see the module docstring), each with the directory
    that must already exist (``None``: create every missing parent; a missing home is never created)."""
    chosen = os.environ.get("NUMBA_CACHE_DIR", "")
    if chosen:
        return [(Path(chosen).absolute(), None)]
    out: list[tuple[Path, Path | None]] = []
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    if os.path.isabs(xdg):
        out.append((Path(xdg) / "iclsafe", None))
    else:
        try:
            home = Path.home()
            out.append((home / ".cache" / "iclsafe", home))
        except RuntimeError:  # no HOME and no password entry: no home to cache in
            pass
    temporary = Path(tempfile.gettempdir()).absolute()
    out.append((temporary / f"iclsafe-{os.geteuid()}", temporary))
    return out


def _prepare(directory: Path, floor: Path | None = None) -> str | None:
    """Create ``directory`` (mode 0700; its missing parents too, up to ``floor``, which must exist) unless it
    exists, and check it: ``None`` if it is usable, else why not."""
    if floor is not None and not floor.is_dir():
        return f"cannot be created ({floor} does not exist)"
    if not os.path.lexists(directory):  # create nothing inside another user's folder
        reason = _above_reason(directory, os.geteuid(), missing_ok=True)
        if reason is not None:
            return reason
    try:
        directory.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        directory.mkdir(mode=0o700, exist_ok=True)
    except OSError as error:
        return f"cannot be created ({error.strerror})"
    reason = unsafe_reason(directory)
    if reason is not None:
        return reason
    try:
        tempfile.TemporaryFile(dir=directory).close()
    except OSError as error:
        return f"cannot be written ({error.strerror})"
    return None


def cache_directory(package: Path = _PACKAGE) -> tuple[Path | None, str | None]:
    """``(directory, None)``: where ``package``'s kernels are cached; or ``(None, notice)``: nowhere, and the line saying why."""
    tag = hashlib.sha256(str(package).encode()).hexdigest()[:16]
    refused = []
    for base, floor in _candidates():
        reason = _prepare(base, floor)
        if reason is None:
            root = base / f"iclsafe-{tag}"
            reason = _prepare(root)
            if reason is None:
                return root, None
            base = root
        refused.append(f"{_shown(base)} {reason}")
    return None, (
        "iclsafe: the compiled kernels are not cached on disk and compile again in every process: "
        f"{'; '.join(refused)} (give NUMBA_CACHE_DIR a directory of yours that other users cannot write)"
    )


class _Locator(_SourceFileBackedLocatorMixin, _CacheLocator):
    """Numba's cache locator for iclsafe's kernels: ``CACHE/<the module's folder in the package>/``.

    The source stamp and disambiguator are Numba's own (the mixin's), so Numba invalidates a kernel
    whose own file changed exactly as it does in-tree; :func:`guard_cache` handles the callees.
    """

    def __init__(self, py_func: Any, py_file: str) -> None:
        assert CACHE is not None
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        folder = Path(py_file).resolve().parent
        try:
            where = CACHE / folder.relative_to(_PACKAGE)
        except ValueError:  # a function of another file decorated with iclsafe's jit
            where = CACHE / "_outside" / self.get_suitable_cache_subpath(py_file)
        self._cache_path = str(where)

    def ensure_cache_path(self) -> None:
        os.makedirs(self._cache_path, mode=0o700, exist_ok=True)
        tempfile.TemporaryFile(dir=self._cache_path).close()

    def get_cache_path(self) -> str:
        return self._cache_path


class _CacheImpl(CompileResultCacheImpl):
    _locator_classes = [_Locator]

    def rebuild(self, target_context: Any, payload: Any) -> Any:
        """Numba's rebuild of a cached compilation, its linking bitcode left unparsed (:mod:`iclsafe._numba_lazy`)."""
        with _numba_lazy.loading(payload[1]):  # (payload: CompileResult._reduce(), its fndesc second)
            return super().rebuild(target_context, payload)


class _IndexFile(IndexDataCacheFile):
    """Numba's index of a kernel's cached compilations, read without failing where it cannot be read whole.

    The index is one pickle of every compiled signature, and a signature names the classes of its arguments: a kernel
    specialised on a class of the user's own (a compiled regressor or rows form registered in their script) writes an
    entry that another process, which cannot import that class, cannot unpickle, and Numba would raise there
    (``ModuleNotFoundError`` from deep inside the first call). Such an index is taken as empty: that process compiles
    the kernel for its own signatures and writes the index again (without the entries it could not read, which the
    other process then compiles again).
    """

    def _load_index(self) -> dict[Any, Any]:
        try:
            return super()._load_index()  # type: ignore[no-any-return]
        except (ImportError, AttributeError, EOFError, pickle.UnpicklingError, TypeError, ValueError):
            return {}


class _FunctionCache(FunctionCache):
    _impl_class = _CacheImpl

    def __init__(self, py_func: Any) -> None:
        super().__init__(py_func)
        index = self._cache_file
        self._cache_file = _IndexFile(index._cache_path, index._index_name[: -len(".nbi")], index._source_stamp)


CACHE: Path | None
"""The directory iclsafe's kernels are cached in, or ``None`` (no safe place, or the JIT is disabled)."""
NOTICE: str | None
"""The one line printed to stderr when the kernels cannot be cached, else ``None``."""
CACHE, NOTICE = (None, None) if _DISABLED else cache_directory()
if CACHE is not None:
    _numba_lazy.install()  # (a warm start loads the kernels without their linking bitcode)
_noticed = False


_SHOWN = "ICLSAFE_CACHE_NOTICE_SHOWN"  # set once the line is printed: the campaign's worker processes inherit it


def _notice(line: str) -> None:
    """Print ``line`` to stderr once: once per process, and not again in the processes it starts."""
    global _noticed
    if not _noticed and not os.environ.get(_SHOWN):
        print(line, file=sys.stderr)
        os.environ[_SHOWN] = "1"
    _noticed = True


config: Any = _numba_config  # (Numba's settings are module attributes that mypy does not see)

OPTIMISATION_LEVEL = 1
"""LLVM's optimisation level for the passes over iclsafe's kernels (Numba's default is 3; module docstring)."""
VECTORISE = False
"""Whether LLVM vectorises iclsafe's kernels' loops (Numba's default is ``True``; module docstring)."""


def _settings() -> dict[str, Any]:
    """The Numba settings iclsafe's kernels compile with: :data:`OPTIMISATION_LEVEL` and :data:`VECTORISE`, except
    where the environment sets them."""
    chosen: dict[str, Any] = {}
    if "NUMBA_OPT" not in os.environ:
        chosen["OPT"] = type(config.OPT)(OPTIMISATION_LEVEL)
    for name in ("LOOP_VECTORIZE", "SLP_VECTORIZE"):
        if f"NUMBA_{name}" not in os.environ:
            chosen[name] = VECTORISE
    return chosen


_SETTINGS = _settings()


def _compiled_with_settings(compile_signature: Callable[..., Any]) -> Callable[..., Any]:
    """``compile_signature`` (a dispatcher's ``compile``) run with :data:`_SETTINGS` in Numba's config, restored after
    (a kernel it calls compiles inside it, with the same settings)."""

    def compile(sig: Any) -> Any:
        saved = {name: getattr(config, name) for name in _SETTINGS}
        for name, value in _SETTINGS.items():
            setattr(config, name, value)
        try:
            return compile_signature(sig)
        finally:
            for name, value in saved.items():
                setattr(config, name, value)

    return compile


def jit(function: F) -> F:
    """Compile ``function`` with Numba in nopython mode, cached on disk in :data:`CACHE` (see the module docstring)."""
    return _jit(function, "never")


def inline_jit(function: F) -> F:
    """:func:`jit` for a small helper that compiled callers take into their own code (Numba's ``inline="always"``):
    a compiled function that calls another counts references on its arrays around the call (``iclsafe._borrow``), one
    that calls nothing has them pruned. Called from Python it is an ordinary compiled function."""
    return _jit(function, "always")


def _jit(function: F, inline: Literal["never", "always"]) -> F:
    dispatcher: Any = njit(cache=False, inline=inline)(function)
    if _DISABLED or not hasattr(dispatcher, "py_func"):
        return dispatcher
    dispatcher.compile = _compiled_with_settings(dispatcher.compile)
    if CACHE is None:
        _notice(NOTICE or "iclsafe: the compiled kernels are not cached on disk")
        return dispatcher
    try:  # what Dispatcher.enable_caching does, with iclsafe's locator
        dispatcher._cache = _FunctionCache(dispatcher.py_func)
    except (RuntimeError, OSError) as error:  # the directory vanished or filled up since it was checked
        _notice(f"iclsafe: the compiled kernels are not cached on disk ({CACHE}: {error})")
    return dispatcher


def _uses_jit(path: Path) -> bool:
    try:
        text = path.read_text(encoding="utf-8")
    except OSError:
        return False
    return _MARK.search(text) is not None


_SETTINGS_KEY = "(llvm settings)"
"""The stamp's entry for :data:`_SETTINGS` (not a file name)."""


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
    found[_SETTINGS_KEY] = [repr(sorted((name, int(value)) for name, value in _SETTINGS.items())), 0, True]
    return found


def _kernel_stamp(sources: dict[str, list[Any]]) -> dict[str, list[Any]]:
    """What the cached kernels depend on: the kernel sources, this module and the LLVM settings."""
    return {key: entry for key, entry in sources.items() if entry[2] or key == "_jit.py" or key == _SETTINGS_KEY}


def _clear_cache(cache: Path) -> None:
    for pattern in ("*.nbi", "*.nbc"):
        for cached in cache.rglob(pattern):
            try:
                cached.unlink()
            except OSError:
                pass


def guard_cache(package: Path = _PACKAGE, cache: Path | None = None) -> bool:
    """Delete the cached kernels in ``cache`` if one of ``package``'s kernel sources changed since they were cached.

    ``cache`` is the package's cache directory (default :data:`CACHE`; with none, nothing to guard).
    Returns ``True`` if it deleted them. The stamp is ``cache/kernel_sources.json``.
    """
    cache = CACHE if cache is None else cache
    if os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0") or cache is None:
        return False
    stamp = cache / "kernel_sources.json"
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
        _clear_cache(cache)
    try:
        temporary = stamp.with_name(f".{stamp.name}.{os.getpid()}")
        temporary.write_text(json.dumps(sources), encoding="utf-8")
        os.replace(temporary, stamp)
    except OSError:
        pass
    return cleared


guard_cache()
