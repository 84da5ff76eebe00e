"""The barrier-kind dispatch is checked-in source, equal to what the registry generates, and nothing is generated at run time.

The dispatch used to be written at import into ``barriers/__pycache__`` or a fixed folder of the
temporary directory and imported from there (issue 28): these tests hold the replacement to its
promises -- the checked-in file is exactly what ``python -m iclsafe.barriers._dispatch_source``
writes (so it cannot drift from the registry), a stale one is refused in one line, and importing
the package loads every iclsafe module from the package's own directory.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

import iclsafe
from iclsafe.barriers import CompiledBarrier, KeepOutDisk
from iclsafe.barriers._dispatch_source import GENERATED, dispatch_source, main, package_barriers
from iclsafe.exceptions import ConfigurationError


def test_the_checked_in_dispatch_is_what_the_registry_generates() -> None:
    assert GENERATED.read_text(encoding="utf-8") == dispatch_source(package_barriers()), (
        "iclsafe/barriers/_kind_dispatch.py is stale: run python -m iclsafe.barriers._dispatch_source"
    )
    assert main(["--check"]) == 0
    assert sorted(package_barriers()) == [0, 1, 2, 3]


def test_the_generator_reports_a_stale_file_and_writes_only_when_asked(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                        capsys: pytest.CaptureFixture[str]) -> None:
    import iclsafe.barriers._dispatch_source as source

    stale = tmp_path / "_kind_dispatch.py"
    stale.write_text("# stale\n", encoding="utf-8")
    monkeypatch.setattr(source, "GENERATED", stale)
    assert source.main(["--check"]) == 1
    assert capsys.readouterr().err.count("\n") == 1
    assert stale.read_text(encoding="utf-8") == "# stale\n"  # --check writes nothing
    assert source.main([]) == 0
    assert stale.read_text(encoding="utf-8") == GENERATED.read_text(encoding="utf-8")


def test_a_stale_dispatch_is_refused_in_one_line_naming_the_file_and_the_fix() -> None:
    """A compiled barrier added to the package without regenerating, or a kind whose kernels are another barrier's."""
    from iclsafe.barriers import dispatch

    registry = package_barriers()
    added = {**registry, 9: KeepOutDisk}
    with pytest.raises(ConfigurationError) as raised:
        dispatch._check(added)
    message = str(raised.value)
    assert "\n" not in message and str(GENERATED) in message
    assert "kinds [0, 1, 2, 3]" in message and "[0, 1, 2, 3, 9]" in message
    assert "python -m iclsafe.barriers._dispatch_source" in message
    swapped = {**registry, 2: registry[3]}
    with pytest.raises(ConfigurationError, match=r"calls other kernels than KeepOutCapsule\.value_kernel"):
        dispatch._check(swapped)
    dispatch._check(registry)  # the package's own registry passes


def test_a_barrier_of_the_users_own_leaves_the_dispatch_as_it_is() -> None:
    assert all(cls.__module__.startswith("iclsafe.") for cls in package_barriers().values())
    assert set(package_barriers()) <= set(CompiledBarrier.registry)


def test_every_iclsafe_module_is_loaded_from_the_package_directory() -> None:
    """In a fresh interpreter that imports the row kernels (and so the dispatch): no iclsafe module comes from
    anywhere else (the old dispatch came from a generated file in __pycache__ or the temporary directory)."""
    package = Path(iclsafe.__file__).resolve().parent
    code = (
        "import sys, iclsafe.dynamics._rows_kernels\n"
        "for name, m in sorted(sys.modules.items()):\n"
        "    if name.startswith('iclsafe'):\n"
        "        print(name, getattr(m, '__file__', None))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    loaded = dict(line.split(" ", 1) for line in done.stdout.splitlines())
    assert "iclsafe.barriers._kind_dispatch" in loaded
    outside = {name: path for name, path in loaded.items()
               if path == "None" or package not in Path(path).resolve().parents or "__pycache__" in Path(path).parts}
    assert outside == {}


def test_values_at_is_each_barriers_own_value_at_every_point() -> None:
    """``values_at`` (one compiled call through the dispatch) gives each package barrier's own ``value`` (its kernel
    called per point) at every point, to the bit, in the points' shape; a barrier outside the dispatch goes through
    its own method."""
    import numpy as np

    from iclsafe.barriers import FunctionBarrier, HalfPlane, KeepOutCapsule, Parabola
    from iclsafe.barriers.dispatch import KINDS, values_at

    barriers = [HalfPlane([1.0, -2.0], 0.3), Parabola(0.7), KeepOutDisk([0.2, -0.1], 0.4),
                KeepOutCapsule([0.0, 0.0], [1.0, 0.5], 0.2)]
    assert sorted(type(b).kind for b in barriers) == sorted(KINDS)  # every kind of the dispatch
    points = np.random.default_rng(3).uniform(-2.0, 2.0, size=(4, 50, 2))
    for barrier in barriers:
        got = values_at(barrier, points)
        assert got.shape == (4, 50)
        expected = barrier.value(points)
        assert np.array_equal(got, expected), type(barrier).__name__
        assert np.ptp(got) > 0.1  # (the points straddle each barrier's level sets: not a constant)
    ellipse = FunctionBarrier(lambda y: float(y[0] ** 2 + 2.0 * y[1] ** 2 - 1.0), lambda y: np.array([2.0 * y[0], 4.0 * y[1]]), dim=2)
    assert np.array_equal(values_at(ellipse, points[0]), [p[0] ** 2 + 2.0 * p[1] ** 2 - 1.0 for p in points[0]])
