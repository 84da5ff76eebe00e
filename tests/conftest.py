"""Shared fixtures and helpers."""

from __future__ import annotations

import os
import subprocess
import sys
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
