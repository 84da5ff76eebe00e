"""Safety campaigns (issue 12): seeded episodes, engines, results that survive a kill, resume, replay, bad input.

Fast: a few point-mass episodes of 0.3-0.4 s. The issue's acceptance campaigns (hundreds of
30 s episodes) run only with ``ICLSAFE_FULL_CAMPAIGNS=1``.
"""

from __future__ import annotations

import importlib.util
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import FULL_CAMPAIGNS, REPO
from iclsafe.campaign import (
    CampaignSettings,
    EpisodeRow,
    PaperExampleRandomizer,
    PointMassRandomizer,
    ResultStore,
    barrier_values,
    draw_episode,
    read_results,
    summarize,
)
from iclsafe.campaign.row import NOT_REPRODUCED
from iclsafe.campaign.store import parts_dir
from iclsafe.command import main

SMALL = ["point_mass", "--episodes", "5", "--seed", "11", "--modes", "icl", "robust", "--duration", "0.4", "--no-progress"]
SMALL_SETTINGS = CampaignSettings("point_mass", 5, seed=11, modes=("icl", "robust"), duration=0.4)


def comparable(rows: list[EpisodeRow]) -> list[dict]:
    """The rows without the columns a re-run does not reproduce (wall time)."""
    return [{k: v for k, v in r.to_dict().items() if k not in NOT_REPRODUCED} for r in rows]


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The small campaign, uninterrupted, on 2 workers."""
    path = tmp_path_factory.mktemp("reference") / "small.parquet"
    assert main(["campaign", *SMALL, "--workers", "2", "--results", str(path)]) == 0
    return path


def test_corners_of_theta_come_first_and_the_draws_are_inside() -> None:
    settings = CampaignSettings("point_mass", 10, seed=3)
    randomizer = PointMassRandomizer()
    theta = randomizer.parameter_set()
    specs = [draw_episode(settings, i) for i in range(10)]
    corners = {tuple(np.where(np.array(b, dtype=bool), theta.upper, theta.lower)) for b in np.ndindex(2, 2, 2)}
    assert {s.theta_true for s in specs[:8]} == corners
    assert specs[8].theta_true not in corners and theta.contains(specs[8].theta_true)
    for spec in specs:
        assert theta.contains(spec.theta_hat_0) and spec.q0 is not None
        h, psi = barrier_values(randomizer.build(spec, "icl"), np.array(spec.q0))
        assert h.max() < -randomizer.margin and psi.max() <= 0.0
        assert 0.0 <= spec.reference_phase < 2 * np.pi and 0.8 <= spec.reference_scale <= 1.2 and spec.icl_gain_factor == 1.0
    assert draw_episode(settings, 9) == specs[9]  # deterministic
    # The root seed's spawned children: episode i draws from SeedSequence(S).spawn(N)[i].
    child = np.random.SeedSequence(3).spawn(10)[9]
    assert (specs[9].seed_entropy, specs[9].seed_spawn_key) == (child.entropy, child.spawn_key)
    gains = [draw_episode(CampaignSettings("point_mass", 10, seed=3, randomize_gain=True), i) for i in range(10)]
    assert all(0.5 <= g.icl_gain_factor <= 2.0 for g in gains) and len({g.icl_gain_factor for g in gains}) == 10
    assert [g.theta_true for g in gains] == [s.theta_true for s in specs]  # the gain is a draw of its own


def test_paper_example_draws_keep_assumption_one() -> None:
    settings = CampaignSettings("paper_example", 4, seed=0)
    config = PaperExampleRandomizer().config
    for i in range(4):
        spec = draw_episode(settings, i)
        assert np.linalg.norm(spec.theta_true) <= config.theta_bar
        assert np.linalg.norm(spec.theta_hat_0) <= config.theta_bar
        assert np.linalg.norm(np.subtract(spec.theta_hat_0, spec.theta_true)) <= config.vartheta_bar


def test_rows_do_not_depend_on_the_workers(reference: Path, tmp_path: Path) -> None:
    one = tmp_path / "one.parquet"
    assert main(["campaign", *SMALL, "--workers", "1", "--results", str(one)]) == 0
    settings, rows = read_results(reference)
    assert settings == SMALL_SETTINGS and len(rows) == 10
    assert [r.status for r in rows] == ["completed"] * 10
    assert comparable(read_results(one)[1]) == comparable(rows)


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="ray is not installed (pip install 'iclsafe[ray]')")
def test_ray_gives_the_same_rows_as_local(reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "ray.parquet"
    assert main(["campaign", *SMALL, "--engine", "ray", "--workers", "2", "--results", str(out)]) == 0
    assert comparable(read_results(out)[1]) == comparable(read_results(reference)[1])


@pytest.mark.parametrize(("signum", "status"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_killed_campaign_resumes_to_the_uninterrupted_table(reference: Path, tmp_path: Path, signum: int, status: int) -> None:
    out = tmp_path / "killed.parquet"
    cmd = [sys.executable, "-m", "iclsafe.command", "campaign", *SMALL, "--workers", "1", "--results", str(out)]
    proc = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while not list(parts_dir(out).glob("part-*.parquet")) and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == status, err
    assert "--resume" in err
    settings, partial = read_results(out)
    assert not parts_dir(out).exists()  # consolidated into the one file
    assert 0 < len(partial) < 10, "the signal should land mid-way"
    assert settings == SMALL_SETTINGS
    assert main(["campaign", *SMALL, "--workers", "2", "--results", str(out), "--resume"]) == 0
    _, resumed = read_results(out)
    _, full = read_results(reference)
    assert comparable(resumed) == comparable(full)
    assert summarize(settings, resumed).table() == summarize(settings, full).table()


def test_replay_reproduces_a_row(reference: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rrd = tmp_path / "replay.rrd"
    assert main(["replay", str(reference), "--episode", "3", "--mode", "icl", "--rrd", str(rrd)]) == 0
    out = capsys.readouterr().out
    assert "reproduced" in out and "differs" not in out and rrd.stat().st_size > 1000


def test_an_episode_that_raises_is_an_error_row(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "errors.parquet"
    args = ["campaign", "campaign_factories:failing_point_mass", "--episodes", "3", "--modes", "icl", "--duration", "0.2",
            "--workers", "2", "--no-progress", "--results", str(out), "--summary", str(tmp_path / "s.json")]
    assert main(args) == 0
    _, rows = read_results(out)
    assert [r.status for r in rows] == ["completed", "error", "completed"]
    bad = rows[1]
    assert "RuntimeError: boom in episode one" in bad.error and bad.seed_spawn_key == (1,) and bad.max_barrier is None
    assert bad.theta_true == rows[1].theta_true and len(bad.theta_true) == 3  # the draws are kept: it can be replayed
    assert "errors (stopped or failed)" in capsys.readouterr().out


def test_a_store_reads_leftover_parts_after_a_hard_kill(tmp_path: Path) -> None:
    """SIGKILL leaves part files unconsolidated: reading and --resume see them; consolidation merges them."""
    settings = CampaignSettings("point_mass", 2, seed=0, modes=("icl",), duration=0.1)
    path = tmp_path / "r.parquet"
    store = ResultStore(path, settings)
    assert store.check(resume=False) == set()
    rows = [EpisodeRow.failed(i, "icl", 0, (i,), f"row {i}") for i in range(2)]
    store.append(rows[:1])
    store.append(rows[1:])
    assert not path.exists() and [r.error for r in read_results(path)[1]] == ["row 0", "row 1"]
    assert ResultStore(path, settings).check(resume=True) == {(0, "icl"), (1, "icl")}
    assert store.consolidate() == 2 and path.exists() and not parts_dir(path).exists()


def _one_line_error(capsys: pytest.CaptureFixture[str], status: int, needle: str) -> None:
    err = capsys.readouterr().err
    assert status == 2
    assert err.count("\n") == 1 and err.startswith("iclsafe campaign: error:") and needle in err, err


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["nope", "--episodes", "2"], "unknown scenario 'nope'"),
        (["campaign_factories:not_a_randomizer", "--episodes", "2"], "not an iclsafe.campaign.ScenarioRandomizer"),
        (["point_mass", "--episodes", "0"], "--episodes must be a positive whole number, got 0"),
        (["point_mass", "--episodes", "-3"], "--episodes must be a positive whole number"),
        (["point_mass", "--episodes", "2", "--modes", "icl", "fast"], "unknown mode 'fast'"),
        (["point_mass", "--episodes", "2", "--duration", "0.0005"], "--duration"),
        (["point_mass", "--episodes", "2", "--workers", "0"], "--workers must be a positive whole number"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], needle: str) -> None:
    out = tmp_path / "r.parquet"
    _one_line_error(capsys, main(["campaign", *args, "--results", str(out)]), needle)
    assert not out.exists() and not parts_dir(out).exists()


def test_an_unwritable_results_path_is_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    _one_line_error(capsys, main(["campaign", *SMALL, "--results", str(blocker / "r.parquet")]), "cannot write the results")


def test_an_existing_or_foreign_file_is_never_touched(reference: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "kept.parquet"
    shutil.copy(reference, out)
    before = out.read_bytes()
    _one_line_error(capsys, main(["campaign", *SMALL, "--results", str(out)]), "already exists; --resume continues")
    other = [a if a != "11" else "12" for a in SMALL]
    _one_line_error(capsys, main(["campaign", *other, "--results", str(out), "--resume"]), "is of another campaign (seed 11")
    longer = [a if a != "0.4" else "0.5" for a in SMALL]  # (another duration: a flag given twice is refused on its own)
    _one_line_error(capsys, main(["campaign", *longer, "--results", str(out), "--resume"]), "duration")
    not_results = tmp_path / "other.parquet"
    not_results.write_bytes(b"not parquet")
    _one_line_error(capsys, main(["campaign", *SMALL, "--results", str(not_results), "--resume"]), "not a readable Parquet file")
    assert out.read_bytes() == before and not_results.read_bytes() == b"not parquet"


def test_run_subcommand_runs_a_ready_made_scenario(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "paper_example", "--duration", "0.2", "--mode", "robust"]) == 0
    assert "paper_example [robust]" in capsys.readouterr().out


ACCEPTANCE = [("point_mass", 500), ("two_link_arm", 200), ("paper_example", 200)]


@pytest.mark.skipif(not FULL_CAMPAIGNS, reason="the acceptance campaigns take hours on 2 cores: ICLSAFE_FULL_CAMPAIGNS=1")
@pytest.mark.parametrize(("scenario", "episodes"), ACCEPTANCE)
def test_acceptance_campaign(scenario: str, episodes: int, tmp_path: Path) -> None:
    out = REPO / "out" / f"campaign_{scenario}.parquet"
    args = ["campaign", scenario, "--episodes", str(episodes), "--seed", "1", "--duration", "30", "--results", str(out),
            "--summary", str(out.with_suffix(".json"))]
    if out.exists() or parts_dir(out).exists():
        args.append("--resume")
    assert main(args) == 0
    settings, rows = read_results(out)
    report = summarize(settings, rows)
    print(report.table())
    assert report.rows == episodes * 3
    for mode in ("icl", "oracle"):
        stats = report.modes[mode]
        assert (stats.violation_episodes, stats.certificate_violations, stats.errors) == (0, 0, 0), report.table()
