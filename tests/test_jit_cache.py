"""The kernels' disk cache: where it lives (a per-user directory no other user can write, or none with one line),
and the guard (a changed kernel source clears every cached kernel, nothing else does)."""

from __future__ import annotations

import hashlib
import os
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from iclsafe._jit import guard_cache


def _package(root: Path) -> Path:
    package = root / "pkg"
    (package / "sub").mkdir(parents=True)
    (root / "cache" / "sub").mkdir(parents=True)
    (package / "_jit.py").write_text("def jit(f):\n    return f\n")
    (package / "sub" / "kernels.py").write_text("from .._jit import jit\n\n@jit\ndef f(x):\n    return x\n")
    (package / "plain.py").write_text("X = 1\n")
    return package


def _cached(package: Path) -> list[str]:
    """Two cache files of a kernel of ``package``, in its cache directory (``<root>/cache``, mirroring the package)."""
    cache = package.parent / "cache"
    for name in ("sub/kernels.f-3.py312.nbi", "sub/kernels.f-3.py312.1.nbc"):
        (cache / name).write_bytes(b"x")
    return sorted(p.name for p in cache.rglob("*.nb?"))


def _left(package: Path) -> int:
    return len(list((package.parent / "cache").rglob("*.nb?")))


def _guard(package: Path) -> bool:
    return guard_cache(package, package.parent / "cache")


@pytest.fixture(autouse=True)
def _jit_on(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("NUMBA_DISABLE_JIT", raising=False)


def test_unchanged_sources_keep_the_cache(tmp_path: Path) -> None:
    package = _package(tmp_path)
    _guard(package)  # first sight: writes the stamp
    assert len(_cached(package)) == 2
    assert _guard(package) is False
    assert _left(package) == 2


def test_a_changed_kernel_source_clears_every_cached_kernel(tmp_path: Path) -> None:
    package = _package(tmp_path)
    _guard(package)
    _cached(package)
    kernels = package / "sub" / "kernels.py"
    kernels.write_text(kernels.read_text() + "\n# changed\n")
    assert _guard(package) is True
    assert _left(package) == 0
    assert _guard(package) is False  # the new stamp is kept


def test_a_changed_plain_module_or_a_new_kernel_module(tmp_path: Path) -> None:
    package = _package(tmp_path)
    _guard(package)
    _cached(package)
    (package / "plain.py").write_text("X = 2\n")  # no kernels in it: the cache stays
    assert _guard(package) is False
    assert _left(package) == 2
    (package / "new.py").write_text("from ._jit import jit\n")  # a kernel source added: cleared
    assert _guard(package) is True
    assert _left(package) == 0



def test_a_module_of_numba_extensions_is_a_kernel_source_whatever_it_imports_first(tmp_path: Path) -> None:
    """A module that defines Numba overloads or intrinsics (``iclsafe/_borrow.py``, ``mujoco_calls.py``) is compiled
    into the kernels that call it: changing it clears the cache, whichever name its ``numba.extending`` import
    names first."""
    package = _package(tmp_path)
    extension = package / "extension.py"
    extension.write_text("from numba.extending import intrinsic, overload\n")
    _guard(package)
    _cached(package)
    extension.write_text(extension.read_text() + "\n# changed\n")
    assert _guard(package) is True
    assert _left(package) == 0


@pytest.mark.parametrize("imports", ["from ._jit import inline_jit, jit", "from .._jit import inline_jit", "from ._jit import jit"])
def test_a_module_importing_any_decorator_of_jit_is_a_kernel_source(tmp_path: Path, imports: str) -> None:
    """``from .._jit import inline_jit, jit`` marks a kernel source as ``from .._jit import jit`` does (it did not,
    and edits of the five modules written so, ``_linalg.py`` and the filter's kernels among them, left their callers'
    cached code stale)."""
    package = _package(tmp_path)
    module = package / "sub" / "more.py"
    module.write_text(imports + "\n")
    _guard(package)
    _cached(package)
    module.write_text(module.read_text() + "\n# changed\n")
    assert _guard(package) is True
    assert _left(package) == 0


def test_every_module_of_the_package_with_a_kernel_is_a_kernel_source() -> None:
    """Every module of iclsafe that compiles a kernel (calls ``jit``/``inline_jit`` as a decorator) or defines a Numba
    extension is one the guard watches."""
    import re

    from iclsafe import _jit

    package = Path(_jit.__file__).parent
    decorated = re.compile(r"^@(inline_jit|jit|overload|intrinsic|lower_builtin|type_callable|overload_method)\b", re.MULTILINE)
    kernels = [p for p in package.rglob("*.py") if decorated.search(p.read_text(encoding="utf-8"))]
    assert len(kernels) >= 20
    unseen = [p.relative_to(package).as_posix() for p in kernels if not _jit._uses_jit(p)]
    assert unseen == []


def test_a_read_only_package_is_guarded_too(tmp_path: Path) -> None:
    """The cache is the user's, not the package's: a read-only install upgraded under it must not keep stale callers."""
    package = _package(tmp_path)
    _guard(package)
    _cached(package)
    kernels = package / "sub" / "kernels.py"
    kernels.write_text(kernels.read_text() + "\n# upgraded\n")
    for folder in (package / "sub", package):
        folder.chmod(0o555)
    try:
        assert _guard(package) is True
        assert _left(package) == 0
    finally:
        for folder in (package, package / "sub"):
            folder.chmod(0o755)


# ------------------------------------------------------------------ where the cache may live
def test_unsafe_reason_accepts_only_a_directory_of_yours_that_no_one_else_can_swap(tmp_path: Path) -> None:
    from iclsafe._jit import unsafe_reason

    mine = tmp_path / "mine"
    mine.mkdir(mode=0o700)
    assert unsafe_reason(mine) is None
    assert unsafe_reason(mine, uid=os.geteuid() + 4242) == f"is owned by uid {os.geteuid()}, not by you (uid {os.geteuid() + 4242})"
    mine.chmod(0o777)
    assert unsafe_reason(mine) == "is writable by other users (mode 0777)"
    mine.chmod(0o700)
    link = tmp_path / "link"
    link.symlink_to(mine)
    assert unsafe_reason(link) == "is a symbolic link"
    (tmp_path / "file").write_text("")
    assert unsafe_reason(tmp_path / "file") == "is not a directory"
    assert unsafe_reason(tmp_path / "missing").startswith("cannot be read (")
    shared = tmp_path / "shared"
    (shared / "inner").mkdir(parents=True, mode=0o700)
    shared.chmod(0o777)  # anyone may rename inner/ and put their own in its place
    assert unsafe_reason(shared / "inner") == f"is inside {shared}, writable by other users (mode 0777)"
    shared.chmod(0o1777)  # sticky, as /tmp: only inner's owner may rename it
    assert unsafe_reason(shared / "inner") is None


def _environment(monkeypatch: pytest.MonkeyPatch, tmp_path: Path, numba_cache_dir: Path | None = None) -> Path:
    """HOME, TMPDIR (and NUMBA_CACHE_DIR) in ``tmp_path``; returns the temporary directory."""
    import tempfile

    home, temporary = tmp_path / "home", tmp_path / "tmp"
    home.mkdir(mode=0o700)
    temporary.mkdir(mode=0o700)
    monkeypatch.setenv("HOME", str(home))
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setattr(tempfile, "tempdir", str(temporary))
    if numba_cache_dir is None:
        monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    else:
        monkeypatch.setenv("NUMBA_CACHE_DIR", str(numba_cache_dir))
    return temporary


def test_the_cache_goes_to_the_first_safe_per_user_directory_created_0700(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from iclsafe._jit import cache_directory

    temporary = _environment(monkeypatch, tmp_path)
    package = tmp_path / "site" / "iclsafe"
    root, notice = cache_directory(package)
    assert notice is None and root is not None
    assert root.parent == tmp_path / "home" / ".cache" / "iclsafe" and root.name.startswith("iclsafe-")
    assert stat.S_IMODE(root.stat().st_mode) == 0o700 and stat.S_IMODE(root.parent.stat().st_mode) == 0o700
    assert cache_directory(tmp_path / "other" / "iclsafe")[0] != root  # one cache per installed package
    (tmp_path / "home" / ".cache" / "iclsafe").chmod(0o777)  # another user could plant files there
    root, notice = cache_directory(package)
    assert notice is None and root is not None and root.parent == temporary / f"iclsafe-{os.geteuid()}"


def test_no_safe_directory_means_no_cache_and_one_line_naming_each_and_why(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from iclsafe._jit import cache_directory

    temporary = _environment(monkeypatch, tmp_path)
    (tmp_path / "home" / ".cache" / "iclsafe").mkdir(parents=True, mode=0o777)
    (tmp_path / "home" / ".cache" / "iclsafe").chmod(0o777)
    (temporary / "elsewhere").mkdir()
    (temporary / f"iclsafe-{os.geteuid()}").symlink_to(temporary / "elsewhere")
    root, notice = cache_directory(tmp_path / "site" / "iclsafe")
    assert root is None and notice is not None and "\n" not in notice
    assert notice.startswith("iclsafe: the compiled kernels are not cached on disk")
    assert "~/.cache/iclsafe is writable by other users (mode 0777)" in notice
    assert f"{temporary}/iclsafe-{os.geteuid()} is a symbolic link" in notice
    assert "NUMBA_CACHE_DIR" in notice
    assert list((temporary / "elsewhere").iterdir()) == []  # nothing written through the link


def test_numba_cache_dir_is_used_alone_and_checked_like_the_others(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from iclsafe._jit import cache_directory

    chosen = tmp_path / "chosen"
    _environment(monkeypatch, tmp_path, chosen)
    root, notice = cache_directory(tmp_path / "site" / "iclsafe")
    assert notice is None and root is not None and root.parent == chosen
    chosen.chmod(0o777)
    root, notice = cache_directory(tmp_path / "site" / "iclsafe")
    assert root is None and notice is not None and f"{chosen} is writable by other users (mode 0777)" in notice
    assert not (tmp_path / "home" / ".cache").exists()  # the user's choice is not second-guessed with another place


def _compile_one_kernel(env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    code = (
        "import numpy as np\n"
        "from iclsafe.barriers.disk import disk_value\n"
        "assert disk_value(np.array([0.0, 0.0, 1.0]), np.array([3.0, 4.0]), 2) == -4.0\n"
        "print(disk_value.stats.cache_path)\n"
    )
    clean = {k: v for k, v in os.environ.items() if k not in ("NUMBA_DISABLE_JIT", "ICLSAFE_CACHE_NOTICE_SHOWN")}
    return subprocess.run([sys.executable, "-c", code], env={**clean, **env}, capture_output=True, text=True, timeout=300)


def test_a_kernel_is_cached_in_the_per_user_directory_and_nowhere_else(tmp_path: Path) -> None:
    import iclsafe

    chosen = tmp_path / "chosen"
    done = _compile_one_kernel({"NUMBA_CACHE_DIR": str(chosen)})
    assert done.returncode == 0 and done.stderr == "", done.stderr
    tag = hashlib.sha256(str(Path(iclsafe.__file__).resolve().parent).encode()).hexdigest()[:16]
    assert done.stdout.strip() == str(chosen / f"iclsafe-{tag}" / "barriers")
    assert [p.name for p in (chosen / f"iclsafe-{tag}" / "barriers").glob("disk.disk_value-*.nbi")] != []
    assert (chosen / f"iclsafe-{tag}" / "kernel_sources.json").is_file()


def test_an_unsafe_cache_directory_runs_uncached_with_one_line_and_writes_nothing(tmp_path: Path) -> None:
    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    done = _compile_one_kernel({"NUMBA_CACHE_DIR": str(shared)})
    assert done.returncode == 0, done.stderr
    lines = done.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("iclsafe: the compiled kernels are not cached on disk"), done.stderr
    assert f"{shared} is writable by other users (mode 0777)" in lines[0]
    assert done.stdout.strip() == "None"  # Numba's NullCache: no cache path
    assert list(shared.iterdir()) == []


# ------------------------------------------------------------------ the LLVM settings of iclsafe's kernels
def test_the_settings_hold_while_a_kernel_compiles_and_are_restored_after_even_on_an_error() -> None:
    from numba.core import config

    from iclsafe._jit import _SETTINGS, OPTIMISATION_LEVEL, VECTORISE, _compiled_with_settings

    before = {name: getattr(config, name) for name in ("OPT", "LOOP_VECTORIZE", "SLP_VECTORIZE")}
    seen: dict[str, object] = {}

    def compile_signature(sig: object) -> str:
        seen.update({name: getattr(config, name) for name in before})
        if sig == "bad":
            raise TypeError("typing failed")
        return f"compiled {sig}"

    assert _compiled_with_settings(compile_signature)("(float64,)") == "compiled (float64,)"
    expected = {"OPT": OPTIMISATION_LEVEL, "LOOP_VECTORIZE": VECTORISE, "SLP_VECTORIZE": VECTORISE}
    assert {name: seen[name] for name in _SETTINGS} == {name: expected[name] for name in _SETTINGS}
    assert {name: getattr(config, name) for name in before} == before
    with pytest.raises(TypeError, match="typing failed"):
        _compiled_with_settings(compile_signature)("bad")
    assert {name: getattr(config, name) for name in before} == before


def test_numba_settings_in_the_environment_are_the_users_and_the_settings_are_in_the_stamp(tmp_path: Path) -> None:
    code = "from iclsafe._jit import _SETTINGS; print(sorted((k, int(v)) for k, v in _SETTINGS.items()))"
    env = {**os.environ, "NUMBA_OPT": "2", "NUMBA_CACHE_DIR": str(tmp_path / "c")}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[('LOOP_VECTORIZE', 0), ('SLP_VECTORIZE', 0)]"  # no OPT: NUMBA_OPT=2 stays

    from iclsafe import _jit

    package = _package(tmp_path)
    _guard(package)
    _cached(package)
    saved = dict(_jit._SETTINGS)
    try:
        _jit._SETTINGS["LOOP_VECTORIZE"] = True  # kernels compiled with other settings must not be loaded
        assert _guard(package) is True
        assert _left(package) == 0
    finally:
        _jit._SETTINGS.clear()
        _jit._SETTINGS.update(saved)


def test_an_index_naming_a_class_this_process_cannot_import_reads_as_empty(tmp_path: Path) -> None:
    """A kernel specialised on a class of another process's own (a compiled regressor registered in a script) leaves
    an index entry this process cannot unpickle: Numba's reader raises, iclsafe's takes the index as empty."""
    import pickle
    import types

    import numba
    from numba.core.caching import IndexDataCacheFile

    from iclsafe._jit import _IndexFile

    module = types.ModuleType("someone_elses_script")
    exec("class Form(tuple):\n    pass\n", module.__dict__)
    sys.modules["someone_elses_script"] = module
    try:
        key = (("signature", module.Form), "target")
        stamp = (1.0, 2)
        with open(tmp_path / "k.f-1.py311.nbi", "wb") as f:
            pickle.dump(numba.__version__, f, protocol=-1)
            f.write(pickle.dumps((stamp, {key: "k.f-1.py311.1.nbc"}), protocol=-1))
        assert IndexDataCacheFile(str(tmp_path), "k.f-1.py311", stamp)._load_index() == {key: "k.f-1.py311.1.nbc"}
    finally:
        del sys.modules["someone_elses_script"]
    with pytest.raises(ModuleNotFoundError, match="someone_elses_script"):
        IndexDataCacheFile(str(tmp_path), "k.f-1.py311", stamp)._load_index()
    assert _IndexFile(str(tmp_path), "k.f-1.py311", stamp)._load_index() == {}
