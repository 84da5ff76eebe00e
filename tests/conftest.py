"""Shared fixtures and helpers."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
MODELS = REPO / "models"
DEMOS = REPO / "demos"

sys.path.insert(0, str(Path(__file__).resolve().parent))


FULL_ACCEPTANCE = os.environ.get("ICLSAFE_FULL_ACCEPTANCE", "") not in ("", "0")
FULL_CAMPAIGNS = os.environ.get("ICLSAFE_FULL_CAMPAIGNS", "") not in ("", "0")
"""``ICLSAFE_FULL_CAMPAIGNS=1`` runs the issue's acceptance campaigns (hours on 2 cores); otherwise they are skipped."""


def acceptance_duration(full: float, short: float) -> float:
    """The simulated duration of an acceptance run [s]: ``full`` with ``ICLSAFE_FULL_ACCEPTANCE=1``, else ``short`` (CI)."""
    return full if FULL_ACCEPTANCE else short


def run_demo(script: str, *args: str, timeout: float = 600) -> subprocess.CompletedProcess[str]:
    """Run ``demos/<script>`` in a fresh interpreter, as a user would."""
    return subprocess.run(
        [sys.executable, str(DEMOS / script), *args],
        capture_output=True, text=True, timeout=timeout, cwd=REPO,
    )


def heavy_point_mass_xml(tmp_path: Path) -> Path:
    """The point-mass MJCF with mass x1.8 and the two dampings swapped."""
    text = (MODELS / "point_mass.xml").read_text()
    text = text.replace('damping="0.8"', 'damping="@X@"').replace('damping="0.3"', 'damping="0.8"').replace('damping="@X@"', 'damping="0.3"')
    text = text.replace('mass="1.5"', 'mass="2.7"')
    path = tmp_path / "point_mass_heavy.xml"
    path.write_text(text)
    return path


@pytest.fixture
def heavy_model(tmp_path: Path) -> Path:
    return heavy_point_mass_xml(tmp_path)


# The scenarios whose kernels most tests use, in two groups of about equal compile time, one process each.
_WARM_UP_GROUPS = (
    "from iclsafe.scenarios import paper_example, point_mass\n"
    "point_mass(mode='icl').run(0.05)\npaper_example('icl').run(0.05)\n",
    "from iclsafe.scenarios import panda, two_link_arm\n"
    "two_link_arm(mode='icl').run(0.05)\npanda(mode='icl').run(0.05)\n",
)


def _kernel_cache_is_empty() -> bool:
    """Whether the package's kernel cache holds no compiled chunk yet (a fresh clone or a changed kernel source)."""
    from iclsafe import _jit

    if _jit.CACHE is None or _jit._DISABLED:
        return False
    return not any((_jit.CACHE / "simulation").glob("_chunk_kernel.advance-*.nbi"))


def pytest_sessionstart(session: pytest.Session) -> None:
    """With several xdist workers and an empty kernel cache, compile the common kernels first, in two processes that
    compile different ones (:data:`_WARM_UP_GROUPS`), before the workers start.

    Otherwise every worker's first test compiles the same kernels at the same time (each kernel once per worker: a
    cold suite spent minutes of its two cores on duplicates). The tests are the same either way; a failure here is
    not hidden (the processes' output is dropped, and the tests that use those kernels compile and report them)."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        return
    workers = getattr(session.config.option, "numprocesses", None)
    if not (workers == "auto" or workers == "logical" or (isinstance(workers, int) and workers >= 2)):
        return
    if not _kernel_cache_is_empty():
        return
    started = time.perf_counter()
    processes = [subprocess.Popen([sys.executable, "-c", code], cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                 for code in _WARM_UP_GROUPS]
    for process in processes:
        try:
            process.wait(timeout=900)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()
    codes = [process.returncode for process in processes]
    line = (f"conftest: the kernel cache was empty; the common kernels compiled in {time.perf_counter() - started:.0f} s "
            f"before the workers started (exit codes {codes})")
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    if reporter is not None:
        reporter.write_line(line)
