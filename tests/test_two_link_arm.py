"""The two-link arm: the same generic path as the point mass, task-space and joint-limit barriers."""

from __future__ import annotations

import json
import re
from pathlib import Path

import mujoco
import numpy as np
import pytest

from conftest import MODELS, REPO, acceptance_duration, run_demo
from iclsafe import mjcf
from iclsafe.barriers import joint_limit_barriers
from iclsafe.recording import MujocoGeometry
from iclsafe.scenarios import two_link_arm
from iclsafe.simulation import RunSummary

MODES = ("robust", "icl", "oracle")
DURATION = acceptance_duration(60.0, 20.0)  # CI runs 20 s; ICLSAFE_FULL_ACCEPTANCE=1 the 60 s


@pytest.fixture(scope="module")
def arm_runs() -> dict[str, RunSummary]:
    return {mode: two_link_arm(mode=mode).run(DURATION).summary for mode in MODES}


def test_every_mode_keeps_every_barrier(arm_runs: dict[str, RunSummary]) -> None:
    for mode, s in arm_runs.items():
        assert s.steps == round(DURATION * 1000) and s.physics_dt == 0.001
        assert s.barrier_violation_steps == 0 and s.max_barrier < 0, mode
        assert s.infeasible_steps == 0, mode
        assert s.certificate_resets == [], mode  # the self-check raises no false alarm


def test_icl_learns_and_certifies(arm_runs: dict[str, RunSummary]) -> None:
    s = arm_runs["icl"]
    assert s.theta_names == ["mass", "damping_shoulder", "damping_elbow"]
    assert s.theta_true == pytest.approx([2.0, 0.4, 0.2])
    assert s.bound_violation_steps == 0
    assert s.theta_error_final <= 1e-6 * s.theta_error_initial


def test_the_papers_effect_on_the_arm(arm_runs: dict[str, RunSummary]) -> None:
    L = {m: arm_runs[m].late_peak() for m in MODES}
    assert L["robust"] / L["icl"] >= 1.5, L
    assert L["icl"] / L["oracle"] <= 1.25, L


def test_several_barriers_are_active_at_once() -> None:
    """Task-space and joint-limit barriers come close to their margins in the same run."""
    result = two_link_arm(mode="oracle").run(20.0)
    peak = result.trace.h[: result.trace.steps].max(axis=0)
    names = result.trace.names["barriers"]
    close = {n for n, p in zip(names, peak) if p > -0.06}
    assert {"table", "wall", "elbow_max"} <= close, dict(zip(names, peak.round(4)))


def test_joint_limit_barriers_read_the_mjcf_ranges() -> None:
    model = mjcf.load_model(MODELS / "two_link_arm.xml")
    bset = joint_limit_barriers(model, ["shoulder", "elbow"], margin=0.1)
    assert bset.names == ("shoulder_max", "shoulder_min", "elbow_max", "elbow_min")
    y = np.array([1.0, -2.0])
    values = [float(b.value(y)) for b in bset.barriers]
    assert values == pytest.approx([1.0 - 1.5, -1.5 - 1.0, -2.0 - 2.5, -2.5 + 2.0])
    from iclsafe import ModelError

    free = mjcf.load_model(MODELS / "point_mass.xml")
    with pytest.raises(ModelError, match="joint 'x' has no range"):
        joint_limit_barriers(free, ["x"])


def test_recorded_geoms_follow_the_model() -> None:
    """Each geom's recorded primitive, posed by its body's recorded transform, lands where MuJoCo puts the geom."""
    model = mjcf.load_model(MODELS / "two_link_arm.xml")
    geometry = MujocoGeometry(model)
    assert {p.kind for p in geometry.primitives} == {"plane", "cylinder", "capsule", "box"}
    assert not geometry.skipped
    data = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    qs = rng.uniform(-1.5, 1.5, (5, model.nq))
    pos, quat = geometry.body_poses(qs)
    for k, q in enumerate(qs):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        for g, primitive in zip(range(model.ngeom), geometry.primitives):
            body = int(model.geom_bodyid[g])
            if body == 0:
                R_body, p_body = np.eye(3), np.zeros(3)
            else:
                j = geometry.moving_bodies.index(body)
                R = np.zeros(9)
                mujoco.mju_quat2Mat(R, quat[k, j])
                R_body, p_body = R.reshape(3, 3), pos[k, j]
            world = p_body + R_body @ primitive.translation
            R_geom = np.zeros(9)
            mujoco.mju_quat2Mat(R_geom, primitive.quaternion)
            axis = R_body @ R_geom.reshape(3, 3)[:, 2]
            expected = data.geom_xpos[g].copy()
            if primitive.kind == "capsule":
                expected = expected - data.geom_xmat[g].reshape(3, 3)[:, 2] * primitive.length / 2
            np.testing.assert_allclose(world, expected, atol=1e-12)
            np.testing.assert_allclose(axis, data.geom_xmat[g].reshape(3, 3)[:, 2], atol=1e-12)


def test_demo_through_the_command_line(tmp_path: Path) -> None:
    js, rrd = tmp_path / "arm.json", tmp_path / "arm.rrd"
    out = run_demo("two_link_arm.py", "--duration", "1.5", "--summary", str(js), "--rrd", str(rrd))
    assert out.returncode == 0, out.stderr
    s = json.loads(js.read_text())
    assert s["scenario"] == "two_link_arm" and s["steps"] == 1500 and s["barrier_violation_steps"] == 0
    assert rrd.stat().st_size > 10_000
    out = run_demo("two_link_arm.py", "--duration", "1", "--initial-q", "0", "0")
    assert out.returncode == 2 and "barrier 'wall' has h=0.25 > 0" in out.stderr and "Traceback" not in out.stderr


def test_no_model_specific_branch_in_the_library() -> None:
    """Only the layers that wire the ready-made scenarios may know the models (iclsafe/scenarios/, where each
    one is a module with its randomizer, the registry and the commands, and the campaign package's re-exports
    of the randomizers); the estimator, barriers, rows, filter, plants, loop, recording and the campaigns'
    engines, store and registry are generic."""
    names = re.compile(r"point_mass|two_link|shoulder|elbow|end_effector|paper_regressor", re.IGNORECASE)
    wiring = {"cli.py", "command.py", "ready_made.py"}
    campaign_wiring = re.compile(r"^__init__\.py$")
    generic = [
        p for p in (REPO / "iclsafe").rglob("*.py")
        if "scenarios" not in p.parts and p.name not in wiring and not ("campaign" in p.parts and campaign_wiring.search(p.name))
    ]
    assert len(generic) > 20
    offenders = [str(p.relative_to(REPO)) for p in generic if names.search(p.read_text())]
    assert offenders == []
