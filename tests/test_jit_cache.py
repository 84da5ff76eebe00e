"""The kernel cache guard: a changed kernel source clears every cached kernel, nothing else does."""

from __future__ import annotations

from pathlib import Path

import pytest

from iclsafe._jit import guard_cache


def _package(root: Path) -> Path:
    package = root / "pkg"
    (package / "sub" / "__pycache__").mkdir(parents=True)
    (package / "__pycache__").mkdir()
    (package / "_jit.py").write_text("def jit(f):\n    return f\n")
    (package / "sub" / "kernels.py").write_text("from .._jit import jit\n\n@jit\ndef f(x):\n    return x\n")
    (package / "plain.py").write_text("X = 1\n")
    return package


def _cached(package: Path) -> list[str]:
    for name in ("sub/__pycache__/kernels.f-3.py312.nbi", "sub/__pycache__/kernels.f-3.py312.1.nbc"):
        (package / name).write_bytes(b"x")
    return sorted(p.name for p in package.rglob("__pycache__/*.nb?"))


@pytest.fixture(autouse=True)
def _jit_on(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("NUMBA_DISABLE_JIT", raising=False)


def test_unchanged_sources_keep_the_cache(tmp_path: Path) -> None:
    package = _package(tmp_path)
    guard_cache(package)  # first sight: writes the stamp
    assert len(_cached(package)) == 2
    assert guard_cache(package) is False
    assert len(list(package.rglob("__pycache__/*.nb?"))) == 2


def test_a_changed_kernel_source_clears_every_cached_kernel(tmp_path: Path) -> None:
    package = _package(tmp_path)
    guard_cache(package)
    _cached(package)
    kernels = package / "sub" / "kernels.py"
    kernels.write_text(kernels.read_text() + "\n# changed\n")
    assert guard_cache(package) is True
    assert list(package.rglob("__pycache__/*.nb?")) == []
    assert guard_cache(package) is False  # the new stamp is kept


def test_a_changed_plain_module_or_a_new_kernel_module(tmp_path: Path) -> None:
    package = _package(tmp_path)
    guard_cache(package)
    _cached(package)
    (package / "plain.py").write_text("X = 2\n")  # no kernels in it: the cache stays
    assert guard_cache(package) is False
    assert len(list(package.rglob("__pycache__/*.nb?"))) == 2
    (package / "new.py").write_text("from ._jit import jit\n")  # a kernel source added: cleared
    assert guard_cache(package) is True
    assert list(package.rglob("__pycache__/*.nb?")) == []

