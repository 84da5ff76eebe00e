"""The payload scenario (iclsafe/scenarios/payload.py) on the 7-joint arm: with known parameters (oracle) the rows of
the rigid-body form keep every barrier, and a payload changed mid-run is written into the plant whole."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import run_demo

from iclsafe import ConfigurationError
from iclsafe.scenarios import PayloadConfig, payload, payload_parameters
from iclsafe.simulation import TruthChange

pytestmark = pytest.mark.xdist_group("payload")  # (one worker compiles the payload arm's kernels: README, the test command)


def test_oracle_keeps_every_barrier_with_a_payload_that_changes() -> None:
    config = PayloadConfig()
    scenario = payload(mode="oracle", config=config)
    names = scenario.loop.dynamics.theta_names
    before = scenario.theta_true
    heavier = before.copy()
    heavier[:10] += payload_parameters(2.5, (0.0, 0.03, 0.15), (0.001, 0.001, 0.0005)) - payload_parameters(config.mass, config.com, config.moments)
    changes = [TruthChange(0.5, name, float(value)) for name, value in zip(names, heavier) if value != 0.0]
    result = scenario.run(1.0, changes=changes)
    summary = result.summary
    assert summary.steps == 500
    assert summary.barrier_violation_steps == 0 and summary.infeasible_steps == 0 and summary.bound_violation_steps == 0
    assert summary.max_barrier < 0.0
    np.testing.assert_allclose(summary.theta_true_final, heavier, rtol=1e-12, atol=1e-15)
    assert summary.theta_true_final[0] - before[0] == pytest.approx(1.0)


def test_a_payload_outside_its_ranges_is_refused() -> None:
    with pytest.raises(ConfigurationError, match=r"payload mass 4.0 kg is outside payload_mass_range \(0.0, 3.0\)"):
        payload(config=PayloadConfig(mass=4.0))
    with pytest.raises(ConfigurationError, match="payload centre of mass .* is outside the box"):
        payload(config=PayloadConfig(com=(0.2, 0.0, 0.1)))
    with pytest.raises(ConfigurationError, match=r"payload moments \(0.01, 0.0, 0.0\) must each be in \[0, payload_max_moment=0.005\]"):
        payload(config=PayloadConfig(moments=(0.01, 0.0, 0.0)))


@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["--payload", "0.5@0.02"], "payload '0.5@0.02' is not of the form MASS@X,Y,Z (e.g. 0.5@0.02,-0.01,0.13)"),
        (["--payload", "3.5@0,0,0.13"], "payload mass 3.5 kg is outside payload_mass_range (0.0, 3.0)"),
        (["--payload-change", "1:2@0,0.3,0.13"], "payload centre of mass (0.0, 0.3, 0.13) is outside the box"),
        (["--payload-change", "nan:2@0,0,0.13"], "is not of the form T:MASS@X,Y,Z"),
    ],
)
def test_bad_payload_flags_get_a_clear_error_without_traceback(args: list[str], expected: str, tmp_path: Path) -> None:
    summary = tmp_path / "old.json"
    summary.write_text('{"kept": true}')
    out = run_demo("payload.py", "--duration", "0.2", *args, "--summary", str(summary))
    assert out.returncode == 2, out.stderr
    assert expected in out.stderr and "payload.py: error: " in out.stderr and "Traceback" not in out.stderr
    assert json.loads(summary.read_text()) == {"kept": True}


def test_the_demo_changes_the_payload_and_the_self_check_finds_it_on_that_step(tmp_path: Path) -> None:
    """0.5 kg, then 2.5 kg 5 cm further along y at 11 s (when the data have pinned the first payload down: theta_UB
    1.4e-6; at 8 s it is still 0.32 and the change is found 12 steps late, once it is outside the certificate), with the
    filter's guard: the change's ten truth changes on one step, the certificate found false on it and restarted, no
    barrier crossed."""
    summary = tmp_path / "s.json"
    out = run_demo(
        "payload.py", "--duration", "11.1", "--payload", "0.5@0.02,-0.01,0.13", "--payload-change", "11:2.5@0.02,0.04,0.13",
        "--guard-changes", "--summary", str(summary),
    )
    assert out.returncode == 0, out.stderr
    s = json.loads(summary.read_text())
    assert [c["step"] for c in s["truth_changes"]] == [5500] * 10 and s["truth_changes"][0]["name"] == "link7.m"
    assert [r["step"] for r in s["certificate_resets"]] == [5500]
    assert s["bound_violation_steps"] == 1  # the change's own step, before its data exist
    assert s["barrier_violation_steps"] == 0 and s["max_barrier"] < 0.0
    assert s["theta_true_final"][0] == pytest.approx(s["theta_true"][0] + 2.0)


def test_campaign_episodes_draw_consistent_payloads_corners_first() -> None:
    """The payload randomizer: the first episodes take the corners of (mass, centre of mass, dampings), every truth is a
    physically consistent payload in Theta, and the built scenario's truth is the episode's."""
    from iclsafe.campaign import CampaignSettings
    from iclsafe.campaign.registry import resolve
    from iclsafe.campaign.worker import draw_episode
    from iclsafe.dynamics import set_body_parameters
    from iclsafe.scenarios import PANDA_MODEL
    import mujoco

    randomizer = resolve("payload")
    corners = randomizer.corners()
    assert len(corners) == 128
    own = corners[0][0]
    assert {round(c[0] - own, 12) for c in corners} == {0.0, 3.0}
    settings = CampaignSettings("payload", 3, 0, modes=("icl",), duration=30.0)
    model = mujoco.MjModel.from_xml_path(str(PANDA_MODEL))
    for i in range(3):
        episode = draw_episode(settings, i)
        np.testing.assert_array_equal(episode.theta_true, corners[i])
        assert randomizer.parameter_set().contains(np.array(episode.theta_true))
        set_body_parameters(model, "link7", np.array(episode.theta_true[:10]))  # raises if not consistent
        scenario = randomizer.build(episode, "icl")
        np.testing.assert_allclose(scenario.theta_true, episode.theta_true, rtol=0, atol=1e-15)


def test_the_nominal_clips_its_position_error_at_error_limit() -> None:
    """The scenario's computed torque with ``error_limit`` (a saturated PD): the commanded acceleration is the one
    for the error clipped to +-0.2 rad, checked against the unclipped controller at a state 2 rad behind the reference
    in one joint and 0.1 rad in another (the arm's own inverse dynamics turns either into torques)."""
    from iclsafe.control import ComputedTorque, JointSinusoids

    scenario = payload(mode="oracle")
    dyn = scenario.loop.dynamics
    reference = JointSinusoids(np.zeros(7), 0.0, 1.0)  # at rest at 0
    q, v = np.zeros(7), np.zeros(7)
    q[1], q[3] = -2.0, -0.1
    dyn.update(q, v, 0.0)
    theta = scenario.theta_true
    clipped, _ = ComputedTorque(reference, kp=100.0, kd=20.0, error_limit=0.2).compute(dyn, 0.0, q, v, theta)
    command = np.zeros(7)
    command[1], command[3] = 100.0 * 0.2, 100.0 * 0.1  # joint 2's 2 rad clipped to 0.2, joint 4's 0.1 kept
    np.testing.assert_allclose(clipped, dyn.inverse_dynamics(command, theta), rtol=1e-12, atol=1e-12)
    plain, _ = ComputedTorque(reference, kp=100.0, kd=20.0).compute(dyn, 0.0, q, v, theta)
    command[1] = 200.0
    np.testing.assert_allclose(plain, dyn.inverse_dynamics(command, theta), rtol=1e-12, atol=1e-12)
    with pytest.raises(ConfigurationError, match=r"error_limit must be positive and finite \(or None\), got -1.0"):
        ComputedTorque(reference, kp=100.0, kd=20.0, error_limit=-1.0)


def _least_crossing_margins(loop, corners: list, barrier_sets: list, barrier: str) -> float:  # type: ignore[no-untyped-def]
    """At rest at the home pose with ``barrier`` at h = -1e-7: the filter's input for a zero nominal, and the least
    ``-h/dt - psi'`` over every barrier and every model of ``corners`` under MuJoCo's own step (>= 0: h(q') <= 0)."""
    from iclsafe.feasibility import FeasibilityOracle
    from iclsafe.scenarios.panda import HOME

    oracle = FeasibilityOracle(corners, barrier_sets, loop.safety_filter.u_lower, loop.safety_filter.u_upper)
    i = loop.barrier_names.index(barrier)
    q, v = np.array(HOME), np.zeros(7)
    q[int(barrier[5]) - 1] += (oracle.targets(q, v)[0][i] + 1e-7) * (-1.0 if barrier.endswith("max") else 1.0)
    h = oracle.targets(q, v)[0]
    assert h[i] == pytest.approx(-1e-7, abs=1e-12) and (h < 0.0).all()
    loop.safety_filter.reset()
    loop.dynamics.update(q, v, 0.0)
    result = loop.safety_filter(loop.row_builder, np.zeros(7), loop.estimator.theta_hat, loop.estimator.theta_ub)
    assert not result.infeasible
    return float(oracle.margins(q, v, result.u, -h / oracle.dt, h).min())


@pytest.mark.parametrize("barrier", ["joint4_max", "joint6_min"])
def test_the_guard_keeps_the_barrier_whatever_payload_the_step_runs_with(barrier: str) -> None:
    """guard_changes at rest on a barrier (h = -1e-7): the oracle filter (0.5 kg, known) holds the arm there, and one
    step with a payload it has not seen, MuJoCo's own step for the 128 corner payloads of the box, crosses the barrier
    for some of them; with the guard no corner payload crosses it, nor any other barrier (margins of -h/dt - psi')."""
    import copy

    import mujoco

    from iclsafe import mjcf
    from iclsafe.scenarios.payload import PayloadRandomizer
    from iclsafe.dynamics import set_body_parameters
    from iclsafe.scenarios import PANDA_MODEL
    from iclsafe.scenarios.panda import barrier_sets

    config = PayloadConfig(mass=0.5, moments=(0.000333, 0.000333, 0.000167))
    arm = mjcf.load_model(PANDA_MODEL)
    corners = []
    for theta in PayloadRandomizer(config).corners():
        model = copy.deepcopy(arm)
        set_body_parameters(model, config.body, theta[:10])
        model.dof_damping[mjcf.uncertain_dofs(model, config.uncertain_joints)] = theta[10:]
        mujoco.mj_setConst(model, mujoco.MjData(model))
        corners.append(model)
    least = {}
    for guard in (False, True):
        loop = payload(mode="oracle", config=PayloadConfig(**{**config.__dict__, "guard_changes": guard})).loop
        least[guard] = _least_crossing_margins(loop, corners, barrier_sets(corners[0], config), barrier)
    print(f"{barrier}: least margin over 128 payloads {least[False]:.3e} unguarded, {least[True]:.3e} guarded")
    assert least[False] < 0.0 <= least[True]


def test_the_guard_works_on_the_compiled_rows_of_an_unknown_total_mass() -> None:
    """The 7-joint arm with an unknown total mass (12-22 kg; the fused compiled rows), 16.7 kg known to the oracle, at
    rest on joint 4's upper barrier: one step of MuJoCo at the 16 corners of Theta crosses it unguarded, not guarded."""
    import itertools

    from iclsafe.scenarios.mujoco_truth import model_with_truth
    from iclsafe.scenarios import PANDA_MODEL, PandaConfig, panda
    from iclsafe.scenarios.panda import barrier_sets

    config = PandaConfig()
    corners = [
        model_with_truth(PANDA_MODEL, config.uncertain_joints, np.where(bits, config.theta_upper, config.theta_lower))
        for bits in itertools.product((False, True), repeat=len(config.theta_lower))
    ]
    least = {}
    for guard in (False, True):
        loop = panda(mode="oracle", config=config).loop
        loop.safety_filter.guard_changes = guard
        least[guard] = _least_crossing_margins(loop, corners, barrier_sets(corners[0], config), "joint4_max")
    print(f"least margin over 16 corners {least[False]:.3e} unguarded, {least[True]:.3e} guarded")
    assert least[False] < 0.0 <= least[True]
