"""The robust start check: ``Scenario.check()`` and ``iclsafe check``."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from conftest import MODELS
from iclsafe.scenarios import TwoLinkArmConfig, panda, point_mass, two_link_arm


@pytest.mark.parametrize("build", [point_mass, panda])
def test_shipped_scenarios_pass_the_robust_start_check(build) -> None:  # type: ignore[no-untyped-def]
    report = build(mode="icl").check()
    assert report.feasible and report.infeasible_steps == 0 and report.rows == ()
    assert report.steps == round(1.0 / build(mode="icl").loop.dynamics.dt)
    assert "feasible on every step" in report.describe()


def test_a_too_wide_theta_fails_names_its_rows_and_what_fixes_it() -> None:
    """The arm with a mass range [1, 6] kg: the robust rows cannot hold it for every mass; raised class-K or
    lifting gains can. Theta narrowed about its centre would leave out the true mass (2 kg), so it is not tried."""
    config = replace(TwoLinkArmConfig(), theta_lower=(1.0, 0.0, 0.0), theta_upper=(6.0, 1.0, 1.0))
    scenario = two_link_arm(mode="icl", config=config)
    before = scenario.run(0.3).summary
    report = scenario.check()
    assert not report.feasible and report.infeasible_steps > 50  # (92 of 1000 with the box rows of step 5; over 100 without)
    assert report.rows and all(r.worst_slack > 0 and r.steps > 0 for r in report.rows)
    assert [r.worst_slack for r in report.rows] == sorted((r.worst_slack for r in report.rows), reverse=True)
    assert set(r.name for r in report.rows) <= set(scenario.loop.barrier_names)
    assert [fix.kind for fix in report.fixes] == ["class_k", "lift"]
    assert report.fixes[0].value == ((24.0, 6.0), (24.0, 6.0))
    assert not any(t.fix.kind == "theta" for t in report.trials) and "leaves out the model's true parameters" in report.untried[0]
    text = report.describe()
    assert "infeasible on" in text and "\n    class-K gains x4: set (table, wall, keep_out) Linear(24) (now 6)" in text
    # the scenario is left as it was: its next run is the run before the check
    after = scenario.run(0.3).summary
    assert scenario.loop.safety_filter.mode.value == "icl"
    assert (after.max_barrier, after.infeasible_steps, after.theta_hat_final) == (before.max_barrier, before.infeasible_steps, before.theta_hat_final)


def _iclsafe(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "iclsafe.command", *args], capture_output=True, text=True, timeout=600)


def test_the_check_command_exit_status_and_report(tmp_path: Path) -> None:
    done = _iclsafe("check", "point_mass")
    assert done.returncode == 0, done.stderr
    assert "point_mass: robust rows over Theta for the first 1 s from the start: feasible on every step (1000 steps)" in done.stdout
    weak = (MODELS / "two_link_arm.xml").read_text().replace('ctrlrange="-40 40"', 'ctrlrange="-3 3"').replace('ctrlrange="-25 25"', 'ctrlrange="-2 2"')
    path = tmp_path / "weak_arm.xml"
    path.write_text(weak)
    # 0.25 s: past where every tried change fails (0.113-0.195 s), so none is printed as a fix (the 1 s took 54 s)
    done = _iclsafe("check", "two_link_arm", "--model", str(path), "--duration", "0.25")
    assert done.returncode == 1, done.stderr
    lines = done.stdout.splitlines()
    assert lines[0].startswith("two_link_arm: robust rows over Theta for the first 0.25 s from the start: infeasible on")
    assert any(line.strip().startswith("row ") and "worst slack" in line for line in lines)
    assert "none of the tried changes makes the start feasible: " in done.stdout and "feasible for the first" not in done.stdout
    done = _iclsafe("check", "two_link_arm", "--initial-q", "9", "9")
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert done.stderr.strip().splitlines() == [
        "iclsafe check two_link_arm: error: the initial state q=[9.0, 9.0] is outside the safe set: barrier 'shoulder_max' "
        "has h=7.5 > 0 (start where every h_i <= 0)"
    ]
    np.testing.assert_equal(done.stdout, "")


def test_the_check_command_takes_a_campaign_scenario_of_your_own(capsys: pytest.CaptureFixture[str]) -> None:
    """``iclsafe check module:factory``: episode N of a campaign scenario (a factory returning a ScenarioRandomizer, as
    ``iclsafe campaign`` takes it), drawn as the campaign draws it; a factory that is not one is one line, exit 2."""
    from iclsafe.command import main

    assert main(["check", "campaign_factories:failing_point_mass", "--episode", "1", "--duration", "0.2"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("point_mass") and "feasible on every step (200 steps)" in out
    assert main(["check", "campaign_factories:not_a_randomizer"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not an iclsafe.campaign.ScenarioRandomizer" in err[0] and "Traceback" not in err[0]
    assert main(["check", "campaign_factories:failing_point_mass", "--episode", "-1"]) == 2
    assert "--episode and --seed must be >= 0, got -1 and 0" in capsys.readouterr().err


def test_the_run_command_takes_a_campaign_scenario_of_your_own(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``iclsafe run module:factory --episode N``: the episode the campaign would run (its drawn truth), with the demos'
    flags; the ready-made scenarios' tuning flags are one line, exit 2, and nothing is written."""
    import json

    from campaign_factories import failing_point_mass
    from iclsafe.command import main

    summary = tmp_path / "s.json"
    assert main(["run", "campaign_factories:failing_point_mass", "--episode", "2", "--seed", "3", "--duration", "0.2",
                 "--mode", "robust", "--summary", str(summary)]) == 0
    s = json.loads(summary.read_text())
    spec = failing_point_mass().draw(2, np.random.SeedSequence(3).spawn(3)[2])
    assert s["mode"] == "robust" and s["steps"] == 200 and s["barrier_violation_steps"] == 0
    np.testing.assert_allclose(s["theta_true"], spec.theta_true, rtol=0, atol=1e-12)
    assert "point_mass [robust]" in capsys.readouterr().out
    refused = tmp_path / "refused.json"
    assert main(["run", "campaign_factories:failing_point_mass", "--icl-gain", "3", "--summary", str(refused)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["iclsafe run campaign_factories:failing_point_mass: error: --icl-gain: a module:factory scenario takes its "
                   "settings from its factory, not from these flags"]
    assert not refused.exists()
