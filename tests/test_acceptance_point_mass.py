"""The core issue's acceptance on the default scenario, 60 s at 1 kHz, and on other true values.

CI runs 30 s (the reference has grown and the estimate converged by 15 s); ``ICLSAFE_FULL_ACCEPTANCE=1`` runs the 60 s.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from conftest import MODELS, acceptance_duration, heavy_point_mass_xml
from iclsafe.scenarios import point_mass
from iclsafe.simulation import RunSummary

MODES = ("robust", "icl", "oracle")
DURATION = acceptance_duration(60.0, 20.0)


@pytest.fixture(scope="module", params=["default", "heavy"])
def runs(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> dict[str, RunSummary]:
    if request.param == "default":
        model: Path = MODELS / "point_mass.xml"
    else:  # mass x1.8, dampings swapped, gains unchanged
        model = heavy_point_mass_xml(tmp_path_factory.mktemp("heavy"))
    return {mode: point_mass(model, mode=mode).run(DURATION).summary for mode in MODES}


def test_every_mode_is_safe_and_feasible(runs: dict[str, RunSummary]) -> None:
    for mode, s in runs.items():
        assert s.steps == round(DURATION * 1000)
        assert s.barrier_violation_steps == 0, mode
        assert s.max_barrier < 0, mode
        assert s.infeasible_steps == 0, mode
        assert s.certificate_resets == [], mode  # the self-check raises no false alarm


def test_icl_certificate_and_convergence(runs: dict[str, RunSummary]) -> None:
    s = runs["icl"]
    assert s.bound_violation_steps == 0
    assert s.theta_error_final <= 1e-6 * s.theta_error_initial
    assert s.theta_bound_final <= 1e-6 * s.theta_error_initial


def test_the_papers_effect(runs: dict[str, RunSummary]) -> None:
    L = {m: runs[m].late_peak() for m in MODES}
    assert L["robust"] / L["icl"] >= 2.0, L  # icl operates closer to the boundary
    assert L["icl"] / L["oracle"] <= 1.25, L  # and approaches the filter that knows theta
