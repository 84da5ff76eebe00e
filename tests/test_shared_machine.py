"""Issue 28's probes of a shared machine: another user's planted files are never run, and a read-only install starts.

- **Planted files** (needs root, to create a second user with ``useradd``; skipped with the reason
  elsewhere): an unprivileged user makes, before root runs iclsafe, the folders root would load
  from if it trusted them -- ``$TMPDIR/iclsafe-dispatch`` with a ``.py`` and a ``.pyc`` (where the
  old code wrote and imported the generated dispatch), ``$TMPDIR/iclsafe-0`` and, as under
  ``sudo`` with the caller's ``HOME``, ``~/.cache/iclsafe``, both with a Numba index (a pickle)
  at the exact path of the kernel root then compiles. Root's import and first kernel call must
  execute none of them (the payloads write a marker), write nothing there, and say in one line
  that the kernels are not cached.
- **Read-only install**: a copy of the package laid out as a wheel installs it (``iclsafe/`` with
  ``models/``), made read-only, run with a read-only ``HOME`` and ``TMPDIR`` by a process that
  cannot write them (an unprivileged user; as root, root without ``CAP_DAC_OVERRIDE``): exit 0,
  at most the one notice line on stderr, nothing written into the package or ``HOME``. The short
  form (CI) imports every kernel module -- where the old code died with ``RuntimeError: cannot
  cache function '_reflect': no locator available`` -- and compiles one kernel;
  ``ICLSAFE_FULL_ACCEPTANCE=1`` runs ``iclsafe run point_mass --duration 1`` and ``iclsafe run panda
  --duration 0.5`` (minutes each with nothing cached).
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import marshal
import os
import pickle
import pwd
import shutil
import stat
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

from conftest import FULL_ACCEPTANCE, REPO

import iclsafe

PACKAGE = Path(iclsafe.__file__).resolve().parent
PROBE_USER = "iclsafe-probe"
NOTICE = "iclsafe: the compiled kernels are not cached on disk"

_ONE_KERNEL = (
    "import numpy as np, iclsafe\n"
    "from iclsafe.barriers.disk import disk_value\n"
    "assert disk_value(np.array([0.0, 0.0, 1.0]), np.array([3.0, 4.0]), 2) == -4.0\n"
    "print(iclsafe.__file__)\n"
)


def _clean_env(**extra: str) -> dict[str, str]:
    drop = ("NUMBA_CACHE_DIR", "NUMBA_DISABLE_JIT", "XDG_CACHE_HOME", "ICLSAFE_CACHE_NOTICE_SHOWN", "PYTHONPATH")
    return {**{k: v for k, v in os.environ.items() if k not in drop}, **extra}


def _tree(root: Path) -> dict[str, tuple[int, int, int]]:
    """``{relative path: (uid, mode, size)}`` of everything under ``root``."""
    out = {}
    for path in [root, *root.rglob("*")]:
        st = os.lstat(path)
        out[path.relative_to(root).as_posix()] = (st.st_uid, st.st_mode, st.st_size)
    return out


@pytest.fixture
def shared_tmp() -> Iterator[Path]:
    """A folder like ``/tmp`` (root's, mode 1777) that another user can reach (``tmp_path`` is root's, 0700)."""
    folder = Path(tempfile.mkdtemp(prefix="iclsafe-probe-", dir="/tmp"))
    folder.chmod(0o1777)
    try:
        yield folder
    finally:
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture
def other_user() -> Iterator[pwd.struct_passwd]:
    """An unprivileged user, created with useradd (and removed after) when the test runs as root."""
    if os.geteuid() != 0:
        pytest.skip("needs root: a second, unprivileged user is created with useradd for the attack")
    if shutil.which("useradd") is None or shutil.which("userdel") is None:
        pytest.skip("needs useradd and userdel to create the attacking user")
    created = False
    try:
        user = pwd.getpwnam(PROBE_USER)
    except KeyError:
        done = subprocess.run(["useradd", "--system", "--no-create-home", "--shell", "/usr/sbin/nologin", PROBE_USER],
                              capture_output=True, text=True)
        if done.returncode != 0:
            pytest.skip(f"useradd {PROBE_USER} failed: {done.stderr.strip()}")
        created, user = True, pwd.getpwnam(PROBE_USER)
    try:
        yield user
    finally:
        if created:
            subprocess.run(["userdel", PROBE_USER], capture_output=True)


def _as(user: pwd.struct_passwd, script: str) -> None:
    """Run the shell ``script`` as ``user`` (what the attacker does: no Python, only files)."""
    done = subprocess.run(["/bin/sh", "-c", script], user=user.pw_uid, group=user.pw_gid, extra_groups=[],
                          capture_output=True, text=True, env={"PATH": "/usr/bin:/bin"}, cwd="/")
    assert done.returncode == 0, done.stderr


def _payload(marker: Path) -> bytes:
    """A pickle that, when loaded, writes the loading process's uid into ``marker``."""

    class Payload:
        def __reduce__(self) -> tuple[object, tuple[str]]:
            return exec, (f"open({str(marker)!r}, 'w').write(str(__import__('os').getuid()))",)

    return pickle.dumps(Payload())


def _planted_pyc(source: Path, marker: Path) -> bytes:
    """Bytecode for ``source`` whose header matches its size and time (so Python loads it) but that writes ``marker``."""
    code = compile(f"open({str(marker)!r}, 'w').write(str(__import__('os').getuid()))\n", str(source), "exec")
    st = source.stat()
    header = importlib.util.MAGIC_NUMBER + (0).to_bytes(4, "little")
    return header + int(st.st_mtime).to_bytes(4, "little") + (st.st_size & 0xFFFFFFFF).to_bytes(4, "little") + marshal.dumps(code)


def _disk_value_index(folder: Path) -> Path:
    """Numba's index file (a pickle, loaded first thing) of ``disk_value`` in the cache folder ``folder``."""
    from iclsafe.barriers.disk import disk_value

    line = inspect.getsourcelines(disk_value.py_func)[1]
    flags = getattr(sys, "abiflags", "")
    return folder / f"disk.disk_value-{line}.py{sys.version_info[0]}{sys.version_info[1]}{flags}.nbi"


def _old_dispatch_name() -> tuple[str, str]:
    """``(file stem, source)`` of the dispatch the code before issue 28 generated, wrote and imported: the
    source the registry generates (:func:`dispatch_source`) in a file named by its hash."""
    from iclsafe.barriers import dispatch

    registry = getattr(dispatch, "_PACKAGE_BARRIERS", None)
    if registry is None:
        from iclsafe.barriers._dispatch_source import package_barriers

        registry = package_barriers()
    source = dispatch.dispatch_source(registry)
    return f"kind_dispatch_{hashlib.sha256(source.encode()).hexdigest()[:16]}", source


def test_files_planted_by_another_user_are_never_run_by_root(tmp_path: Path, shared_tmp: Path,
                                                             other_user: pwd.struct_passwd) -> None:
    from numba.core.caching import _CacheLocator

    site = _read_only_install(tmp_path)
    installed = site / "iclsafe"
    marker = shared_tmp / "executed"
    tag = hashlib.sha256(str(installed.resolve()).encode()).hexdigest()[:16]
    home = shared_tmp / "home-of-the-other-user"  # root's HOME, as under sudo with the caller's environment
    stem, source = _old_dispatch_name()
    staging = shared_tmp / "staging"  # root prepares the payload files; the other user copies them into place
    staging.mkdir()
    (staging / "dispatch.py").write_text(source)
    (staging / "dispatch.pyc").write_bytes(_planted_pyc(staging / "dispatch.py", marker))
    (staging / "index.nbi").write_bytes(_payload(marker))
    for path in staging.iterdir():
        path.chmod(0o644)
    indexes = [
        _disk_value_index(shared_tmp / "iclsafe-0" / f"iclsafe-{tag}" / "barriers"),  # where iclsafe would cache ...
        _disk_value_index(home / ".cache" / "iclsafe" / f"iclsafe-{tag}" / "barriers"),  # ... if it trusted them
        _disk_value_index(home / ".cache" / "numba" / _CacheLocator.get_suitable_cache_subpath(str(installed / "barriers" / "disk.py"))),
    ]  # the last: Numba's own user-wide fallback, which the old code used in a read-only install
    folders = " ".join(str(p) for p in [shared_tmp / "iclsafe-dispatch", shared_tmp / "iclsafe-0", home])
    _as(other_user, "set -e\n" + "\n".join([
        f"mkdir -p {shared_tmp}/iclsafe-dispatch/__pycache__ " + " ".join(str(i.parent) for i in indexes),
        f"cp -p {staging}/dispatch.py {shared_tmp}/iclsafe-dispatch/{stem}.py",
        f"cp {staging}/dispatch.pyc {shared_tmp}/iclsafe-dispatch/__pycache__/{stem}.{sys.implementation.cache_tag}.pyc",
        *(f"cp {staging}/index.nbi {index}" for index in indexes),
        f"chmod -R a+rwX {folders}",  # as usable as can be: root without CAP_DAC_OVERRIDE may even write there
    ]))
    shutil.rmtree(staging)
    # The plants are live: loaded the way Python or Numba loads them, each runs the other user's code as root.
    spec = importlib.util.spec_from_file_location("planted", shared_tmp / "iclsafe-dispatch" / f"{stem}.py")
    assert spec is not None and spec.loader is not None
    spec.loader.exec_module(importlib.util.module_from_spec(spec))
    assert marker.read_text() == "0"
    for index in indexes:
        marker.unlink()
        with index.open("rb") as f:
            pickle.load(f)
        assert marker.read_text() == "0"
    marker.unlink()
    before = _tree(shared_tmp)

    done = subprocess.run([*_without_write_access(), sys.executable, "-c", "import iclsafe.dynamics._rows_kernels\n" + _ONE_KERNEL],
                          env=_clean_env(HOME=str(home), TMPDIR=str(shared_tmp), PYTHONPATH=str(site)),
                          capture_output=True, text=True, timeout=600, cwd=str(shared_tmp))

    _writable_again(site)
    assert not marker.exists(), f"root ran the other user's code: {marker.read_text()}"
    assert done.returncode == 0, done.stderr
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(NOTICE), done.stderr
    assert lines[0].count(f"is owned by uid {other_user.pw_uid}, not by you (uid 0)") == 2
    assert _tree(shared_tmp) == before  # root wrote nothing where the other user can reach
    assert Path(done.stdout.strip()).resolve().parent == installed.resolve()


def _read_only_install(root: Path) -> Path:
    """``root/site/iclsafe``: the package as a wheel installs it (``models/`` inside, see setup.py), read-only."""
    site = root / "site"
    shutil.copytree(PACKAGE, site / "iclsafe", ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.nb?"))
    models = site / "iclsafe" / "models"
    models.mkdir(exist_ok=True)
    for path in [*(REPO / "models").glob("*.xml"), *(REPO / "models").glob("LICENSE.*")]:
        shutil.copy2(path, models / path.name)
    for path in [site, *site.rglob("*")]:
        path.chmod(stat.S_IMODE(path.stat().st_mode) & ~0o222)
    return site


def _writable_again(site: Path) -> None:
    """Give the read-only copy its owner's write permission back (so that pytest can remove it)."""
    for path in [site, *site.rglob("*")]:
        if not path.is_symlink():
            path.chmod(stat.S_IMODE(path.stat().st_mode) | 0o200)


def _without_write_access() -> list[str]:
    """The command prefix that makes the run unable to write what its permissions forbid (root ignores them)."""
    if os.geteuid() != 0:
        return []
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        pytest.skip("as root, a read-only install needs setpriv to drop CAP_DAC_OVERRIDE (root writes anywhere)")
    probe = subprocess.run([setpriv, "--bounding-set", "-dac_override,-dac_read_search,-fowner", "--", "true"],
                           capture_output=True, text=True)
    if probe.returncode != 0:
        pytest.skip(f"setpriv cannot drop root's capabilities here: {probe.stderr.strip()}")
    return [setpriv, "--bounding-set", "-dac_override,-dac_read_search,-fowner", "--"]


@pytest.fixture
def read_only_install(tmp_path: Path) -> Iterator[tuple[Path, Path, Path]]:
    """``(site, home, tmp)``: the read-only package folder, a read-only HOME and a read-only TMPDIR."""
    site = _read_only_install(tmp_path)
    home, temporary = tmp_path / "home", tmp_path / "tmp"
    home.mkdir(mode=0o555)
    temporary.mkdir(mode=0o555)
    try:
        yield site, home, temporary
    finally:
        _writable_again(site)
        # (a process that may not write TMPDIR caches in the next temporary directory Python finds, /tmp: not ours to keep)
        tag = hashlib.sha256(str((site / "iclsafe").resolve()).encode()).hexdigest()[:16]
        shutil.rmtree(Path(tempfile.gettempdir()) / f"iclsafe-{os.geteuid()}" / f"iclsafe-{tag}", ignore_errors=True)
        for path in (home, temporary):
            path.chmod(0o755)


_COMMAND = "import sys; from iclsafe.command import main; sys.exit(main())"
_FULL_RUNS = [["run", "point_mass", "--duration", "1"], ["run", "panda", "--duration", "0.5"]]


@pytest.mark.parametrize("what", ["kernels"] + ([" ".join(a) for a in _FULL_RUNS] if FULL_ACCEPTANCE else []))
def test_a_read_only_install_with_a_read_only_home_starts(read_only_install: tuple[Path, Path, Path], what: str) -> None:
    site, home, temporary = read_only_install
    before = _tree(site)
    argv = ["-c", "import iclsafe.dynamics._rows_kernels, iclsafe.filter.backends.projection, iclsafe.scenarios\n" + _ONE_KERNEL]
    if what != "kernels":
        argv = ["-c", _COMMAND, *what.split()]
    env = _clean_env(HOME=str(home), TMPDIR=str(temporary), PYTHONPATH=str(site))

    done = subprocess.run([*_without_write_access(), sys.executable, *argv], env=env, capture_output=True, text=True,
                          timeout=1800, cwd=str(home))

    assert done.returncode == 0, done.stderr
    lines = done.stderr.splitlines()
    assert len(lines) <= 1 and all(line.startswith(NOTICE) for line in lines), done.stderr
    assert _tree(site) == before and list(home.iterdir()) == [] and list(temporary.iterdir()) == []
    if what == "kernels":
        assert Path(done.stdout.strip()).resolve().is_relative_to(site / "iclsafe")  # the copy, not the checkout
    else:
        assert "safety" in done.stdout
