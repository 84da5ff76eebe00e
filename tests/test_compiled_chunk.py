"""The closed loop as compiled chunks against the same loop step by step, and MuJoCo called from compiled code
against the binding.

The two runs of a pair start from the same scenario and differ only in ``ClosedLoop.chunked``; every column of
their traces (but the wall times) must be equal to the bit, the estimator must end in the same state, and the
chunked run must really have run its steps in chunks (the per-step stages stay near zero). The events a chunk hands
back are run too: infeasible steps (the per-step path does them), a certificate restart after a truth change (the
estimator's update is Python's), a joint limit reached (the plant's error), a stop request.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from iclsafe import mujoco_calls
from iclsafe._jit import jit
from iclsafe.dynamics import RegressorModel
from iclsafe.exceptions import ConfigurationError
from iclsafe.scenarios import gen3, light_arm, panda, paper_example, payload, point_mass, two_link_arm
from iclsafe.scenarios.paper_example import PAPER_MODEL, PaperRegressor
from iclsafe.simulation import StopRequest, TruthChange
from iclsafe.simulation import _chunk_kernel as chunk_kernel
from iclsafe.simulation.compiled_chunk import CompiledSteps
from iclsafe.simulation.loop import ClosedLoop

MODELS = Path(__file__).resolve().parents[1] / "models"
COLUMNS = ("time", "q", "v", "points", "reference", "u_nom", "u", "h", "psi", "theta_con", "slack", "theta_hat", "theta_ub",
           "lambda_min", "theta_true", "active", "infeasible", "fault", "reset")


def _pair(duration: float, make, **run):  # type: ignore[no-untyped-def]
    """The same run step by step and chunked: ``(outcome, loop)`` of each."""
    out = []
    for chunked in (False, True):
        loop: ClosedLoop = make().loop
        loop.chunked = chunked
        out.append((loop.run(duration, keep_trace=True, **run), loop))
    return out


def _assert_same(stepped, chunked) -> None:  # type: ignore[no-untyped-def]
    (a, la), (b, lb) = stepped, chunked
    assert lb.chunk_refusal == "" and b.compiled_steps > 0 and a.compiled_steps == 0
    assert (a.status, a.stop_reason, a.steps, a.first_fault) == (b.status, b.stop_reason, b.steps, b.first_fault)
    assert a.certificate_resets == b.certificate_resets and a.truth_changes == b.truth_changes
    for name in COLUMNS:
        x, y = getattr(a.trace, name)[: a.trace.steps], getattr(b.trace, name)[: b.trace.steps]
        assert x.shape == y.shape and np.array_equal(x, y, equal_nan=True), name
    ea, eb = la.estimator, lb.estimator
    assert np.array_equal(ea.theta_hat, eb.theta_hat) and ea.theta_ub == eb.theta_ub and ea.lambda_min == eb.lambda_min
    assert (ea.n_samples, ea.rejected_increments, ea.rejected_samples) == (eb.n_samples, eb.rejected_increments, eb.rejected_samples)
    assert np.array_equal(ea.gram, eb.gram) and np.array_equal(ea.moment, eb.moment) and ea.gain == eb.gain
    ta, tb = ea.transported_set(), eb.transported_set()
    for name in ("basis", "decay", "steps", "anchor", "theta_hat_0", "allowance"):
        assert np.array_equal(getattr(ta, name), getattr(tb, name)), name
    assert np.array_equal(la.plant.state()[0], lb.plant.state()[0]) and np.array_equal(la.plant.state()[1], lb.plant.state()[1])


def _chunked_share(outcome) -> float:  # type: ignore[no-untyped-def]
    """The share of the run's steps completed inside compiled chunks."""
    return outcome.compiled_steps / outcome.steps


@pytest.mark.parametrize("mode", ["robust", "icl", "oracle"])
def test_chunks_give_the_steps_bit_for_bit(mode: str) -> None:
    stepped, chunked = _pair(3.0, lambda: point_mass(mode=mode))
    _assert_same(stepped, chunked)
    assert _chunked_share(chunked[0]) > 0.9  # (the steps a chunk hands back are the per-step path's)
    assert chunked[1].estimator.n_samples > 50  # (59 samples in 3 s, every one taken inside a chunk: below)


@pytest.mark.parametrize("mode", ["robust", "icl", "oracle"])
def test_the_paper_form_runs_in_chunks_bit_for_bit(mode: str) -> None:
    """The paper example (Euler plant, the paper's regressor compiled, first-order tracking, a ball Theta, inputs
    without limits), with a truth change halfway (the chunk stops before it): every column equal to the per-step run's."""
    change = [TruthChange(1.5, "theta_2", 3.0)]
    stepped, chunked = _pair(3.0, lambda: paper_example(mode), changes=change)
    _assert_same(stepped, chunked)
    assert _chunked_share(chunked[0]) > 0.99
    assert chunked[0].truth_changes[0]["step"] == 1500
    assert chunked[0].trace.theta_true[1499, 1] == 10.0 and chunked[0].trace.theta_true[1500, 1] == 3.0
    if mode == "icl":
        assert chunked[1].estimator.n_samples > 50


def test_a_paper_form_certificate_restart_is_the_per_step_paths() -> None:
    """A truth change the estimator's self-check contradicts: the chunk hands the step's update back (ESTIMATE) and
    the per-step code restarts the certificate, as in the per-step run."""
    change = [TruthChange(10.0, "theta_3", -25.0)]  # (by 10 s the certificate, 3.5, is small enough to be contradicted)
    stepped, chunked = _pair(10.3, lambda: paper_example("icl"), changes=change)
    _assert_same(stepped, chunked)
    assert [r["step"] for r in chunked[0].certificate_resets] == [10000]
    assert chunked[0].trace.reset.nonzero()[0].tolist() == [10000]


def _growing_scenario():  # type: ignore[no-untyped-def]
    """The paper's model with ``theta = (10, 0, 0, 0)`` (``x1' = x1 + dt 10 x1^2``) from ``x = (10, 0)`` at ``dt = 0.01``,
    its inputs limited to ``|u| <= 1`` and one barrier far away (``x1 <= 1e9``): the state grows past the finite
    numbers within a few dozen steps."""
    from iclsafe.barriers import BarrierSet, HalfPlane, Linear
    from iclsafe.control import EllipticSpiral, FirstOrderTracking
    from iclsafe.dynamics import RegressorDynamics
    from iclsafe.filter import Mode
    from iclsafe.parameters import Box
    from iclsafe.plants import EulerPlant
    from iclsafe.scenarios.assembly import EstimatorSettings, closed_loop

    limits = {"u_lower": [-1.0, -1.0], "u_upper": [1.0, 1.0]}
    truth = np.array([10.0, 0.0, 0.0, 0.0])
    plant = EulerPlant(PAPER_MODEL, truth, 0.01, **limits)
    plant.reset(np.array([10.0, 0.0]))
    dynamics = RegressorDynamics(PAPER_MODEL, 0.01, **limits)
    barriers = BarrierSet([HalfPlane.from_coefficients([1.0, 0.0], -1e9, name="far", normalize=False)], gamma=Linear(1.0))
    controller = FirstOrderTracking(EllipticSpiral(radii=(0.1, 0.1), omega=1.0, growth=0.1, max_scale=1.0), 1.0)
    return closed_loop(plant, dynamics, [barriers], controller, Box(truth - 1.0, truth + 1.0), truth, mode=Mode.ORACLE,
                       estimator=EstimatorSettings())


@pytest.mark.filterwarnings("ignore:overflow encountered")
def test_a_paper_form_state_that_leaves_the_finite_numbers_is_the_plants_fault_either_way() -> None:
    """The chunk hands a step whose next state is not finite (``x^T x`` overflows) back to Python, whose step raises
    the plant's fault: the run stops there with the per-step run's rows and reason."""
    outcomes = []
    for chunked in (False, True):
        loop = _growing_scenario()
        loop.chunked = chunked
        outcomes.append((loop.run(1.0, keep_trace=True), loop))
    (a, _), (b, lb) = outcomes
    assert lb.chunk_refusal == "" and b.compiled_steps > 0
    assert a.status == b.status == "stopped" and a.steps == b.steps and 0 < a.steps < 100
    assert a.stop_reason == b.stop_reason and a.stop_reason.startswith("non-finite state x=")
    assert a.first_fault == b.first_fault and a.first_fault["step"] == a.steps
    for name in ("q", "u", "h"):
        assert np.array_equal(getattr(a.trace, name)[: a.steps], getattr(b.trace, name)[: b.steps]), name


def test_a_paper_model_without_a_compiled_regressor_runs_step_by_step() -> None:
    scenario = paper_example("icl")
    structure = scenario.loop.dynamics.structure
    plain = RegressorModel(structure.regressor, np.eye(2), n_states=2, n_inputs=2, n_theta=4)
    scenario.loop.dynamics.structure = scenario.loop.plant.structure = plain
    scenario.loop.run(0.01)
    assert scenario.loop.chunk_refusal == "the regressor has no compiled form (RegressorModel.compiled)"
    with pytest.raises(ConfigurationError, match=r"compiled=\(1, 2\): no compiled regressor is registered for tuple"):
        RegressorModel(structure.regressor, np.eye(2), n_states=2, n_inputs=2, n_theta=4, compiled=(1, 2))
    assert type(PAPER_MODEL.compiled) is PaperRegressor


def test_the_estimators_samples_are_taken_inside_the_chunk(monkeypatch: pytest.MonkeyPatch) -> None:
    """A window closing on the sampling grid does not end a compiled call: 3 s of the point mass in icl
    (59 samples) take 3 calls of at most 1000 steps, with the per-step run's numbers."""
    from iclsafe.simulation import compiled_chunk

    calls: list[int] = []
    advance = compiled_chunk.C.advance

    def counted(*args):  # type: ignore[no-untyped-def]
        out = advance(*args)
        calls.append(int(out[0]))
        return out

    monkeypatch.setattr(compiled_chunk.C, "advance", counted)
    stepped, chunked = _pair(3.0, lambda: point_mass(mode="icl"))
    _assert_same(stepped, chunked)
    assert chunked[1].estimator.n_samples == 59  # (the first window closes at step 100, then one every 50)
    assert calls == [1000, 1000, 1000], calls


@pytest.mark.parametrize("make", [lambda: panda(mode="icl"), lambda: light_arm(mode="robust"), lambda: gen3(mode="oracle"),
                                  lambda: two_link_arm(mode="icl")],
                         ids=["panda-icl", "light_arm-robust", "gen3-oracle", "two_link_arm-icl"])
def test_chains_run_in_chunks_with_mujocos_kinematics_called_from_compiled_code(make) -> None:  # type: ignore[no-untyped-def]
    """Sites moved by hinges: the rows at each input need the kinematics at the next configuration (mj_kinematics,
    mj_comPos, mj_jacSite on a scratch data), called from the compiled step; the two-link arm's task-space controller
    needs the site's Jacobian and its derivative (mj_jacSite, mj_jacDot) on the nominal data."""
    stepped, chunked = _pair(1.0, make)
    _assert_same(stepped, chunked)
    assert _chunked_share(chunked[0]) > 0.8
    assert chunked[1].row_builder._chains  # type: ignore[attr-defined]


@pytest.mark.xdist_group("payload")  # (one worker compiles the payload arm's kernels: README, the test command)
@pytest.mark.parametrize("mode", ["robust", "icl", "oracle"])
def test_the_rigid_body_form_runs_in_chunks_bit_for_bit(mode: str) -> None:
    """The payload arm (the rigid-body form: its update, body regressor, inverse dynamics and ICL data compiled, the
    arm's position servos with force limits, chains): chunked and step by step give the same bits."""
    stepped, chunked = _pair(0.5, lambda: payload(mode=mode))
    _assert_same(stepped, chunked)
    assert _chunked_share(chunked[0]) > 0.8
    assert type(chunked[1].dynamics).__name__ == "RigidBodyDynamics" and chunked[1].row_builder._chains  # type: ignore[attr-defined]


def _badly_scaled_walls():  # type: ignore[no-untyped-def]
    """tests/test_filter.py's walls of ||a|| ~ 1e5 with +-2 N: infeasible from step 2034 on."""
    from iclsafe import mjcf
    from iclsafe.barriers import BarrierSet, HalfPlane, Linear, SitePosition
    from iclsafe.control import ComputedTorque, EllipticSpiral
    from iclsafe.parameters import Box
    from iclsafe.scenarios import POINT_MASS_MODEL, EstimatorSettings, ModelSpec, mujoco_scenario

    model = mjcf.load_model(POINT_MASS_MODEL.read_text().replace('ctrlrange="-20 20"', 'ctrlrange="-2 2"'), is_xml=True)
    walls = BarrierSet(
        [HalfPlane([1e5, 0.0], 0.5e5, name="right", normalize=False), HalfPlane([-1e5, 0.0], 0.5e5, name="left", normalize=False)],
        SitePosition("center", "xy"), gamma=Linear(20.0), lift_gain=20.0,
    )
    reference = EllipticSpiral(radii=(2.0, 0.2), omega=2.0, growth=1.0, max_scale=1.0)
    return mujoco_scenario(
        "badly_scaled", ModelSpec(model, ["x", "y"], initial_q=[0.0, 0.0]), [walls], ComputedTorque(reference, kp=100.0, kd=20.0),
        Box([1.0, 0.0, 0.0], [3.0, 1.5, 1.5]), mode="robust", estimator=EstimatorSettings(gain=10.0),
    )


def test_infeasible_steps_go_to_the_per_step_path_with_the_same_numbers() -> None:
    stepped, chunked = _pair(2.08, _badly_scaled_walls)
    _assert_same(stepped, chunked)
    infeasible = chunked[0].trace.infeasible.nonzero()[0]
    assert infeasible.size > 20 and infeasible[0] > 2000
    assert _chunked_share(chunked[0]) > 0.0


def test_a_certificate_restart_after_a_truth_change() -> None:
    change = [TruthChange(8.0, "mass", 2.6)]  # (by 8 s the certificate is small enough to be contradicted at once)
    stepped, chunked = _pair(8.3, lambda: point_mass(mode="icl"), changes=change)
    _assert_same(stepped, chunked)
    assert [r["step"] for r in chunked[0].certificate_resets] == [8000]
    assert chunked[0].trace.reset.nonzero()[0].tolist() == [8000]


def test_a_joint_limit_stops_the_chunked_run_as_it_stops_the_per_step_run(tmp_path: Path) -> None:
    text = (MODELS / "point_mass.xml").read_text()
    spec = mujoco.MjSpec.from_string(text)
    for joint in spec.joints:
        if joint.name == "x":
            joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            joint.range = [-0.45, 0.45]
    model = spec.compile()
    stepped, chunked = _pair(6.0, lambda: point_mass(model, mode="icl"))
    _assert_same(stepped, chunked)
    assert chunked[0].status == "stopped" and "constraint forces became active" in chunked[0].stop_reason
    assert "LIMIT_JOINT" in chunked[0].stop_reason and chunked[0].steps > 500


def test_a_second_stop_request_inside_a_chunk_ends_the_run_as_a_keyboard_interrupt(monkeypatch: pytest.MonkeyPatch) -> None:
    """A second signal's handler raises KeyboardInterrupt while a compiled chunk runs; Numba then reports a SystemError
    ("returned a result with an exception set") caused by it. The run ends as the per-step path's would (the
    interrupt, not a SystemError), with the steps before the chunk kept."""
    from iclsafe.simulation import _chunk_kernel

    loop = point_mass(mode="icl").loop
    real = _chunk_kernel.advance
    calls = []

    def interrupted(*args):  # type: ignore[no-untyped-def]
        calls.append(args[-3])
        if len(calls) == 3:
            try:
                raise KeyboardInterrupt("second stop request (SIGTERM)")
            except KeyboardInterrupt as cause:
                raise SystemError("CPUDispatcher(advance) returned a result with an exception set") from cause
        return real(*args)

    monkeypatch.setattr(_chunk_kernel, "advance", interrupted)
    outcome = loop.run(5.0)
    assert isinstance(outcome.error, KeyboardInterrupt) and "second stop request" in str(outcome.error)
    assert outcome.steps == calls[2] and outcome.steps > 0  # (the rows before the interrupted chunk)


def test_a_stop_request_ends_the_chunked_run_at_a_step_boundary() -> None:
    class StopAt:
        def __init__(self, stop: StopRequest) -> None:
            self.stop = stop

        def write(self, trace, start, stop) -> None:  # type: ignore[no-untyped-def]
            self.stop.request("enough")

        def close(self) -> None:
            pass

    stop = StopRequest()
    loop = point_mass(mode="icl").loop
    outcome = loop.run(3.0, sinks=[StopAt(stop)], chunk_steps=700, stop=stop)
    assert (outcome.status, outcome.stop_reason, outcome.steps) == ("interrupted", "enough", 700)
    assert loop.chunk_refusal == "" and outcome.compiled_steps == 700  # (every step of the first chunk compiled)


def test_a_loop_without_compiled_parts_says_why_it_runs_step_by_step() -> None:
    loop = point_mass(mode="icl", solver="piqp").loop
    loop.run(0.01)
    assert loop.chunk_refusal == "the filter has no compiled bound or QP"
    loop.use_compiled(False)
    loop.run(0.01)
    assert loop.chunk_refusal == "the filter has no compiled bound or QP"
    loop.dynamics.__class__ = type("MyDynamics", (type(loop.dynamics),), {})  # (a subclass may override the maths)
    loop.run(0.01)
    assert loop.chunk_refusal == "the dynamics are MyDynamics"


# ------------------------------------------------------------- MuJoCo's calls
@jit
def _calls(model, data, steps, M, jacp, site):  # type: ignore[no-untyped-def]
    for _ in range(steps):
        mujoco_calls.step(model, data)
    mujoco_calls.fwd_position(model, data)
    mujoco_calls.fwd_velocity(model, data)
    mujoco_calls.full_m(model, data, M)
    mujoco_calls.jac_site(model, data, jacp, site)


def test_mujocos_functions_called_from_compiled_code_equal_the_bindings() -> None:
    model = mujoco.MjModel.from_xml_path(str(MODELS / "panda.xml"))
    compiled, bound = mujoco.MjData(model), mujoco.MjData(model)
    for data in (compiled, bound):
        data.qpos[:] = model.qpos0 + 0.05
        data.ctrl[:] = np.linspace(-1.0, 1.0, model.nu)
    site = model.nsite - 1
    M1, M2 = np.zeros((model.nv, model.nv)), np.zeros((model.nv, model.nv))
    J1, J2 = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    _calls(mujoco_calls.handle(model), mujoco_calls.handle(compiled), 50, M1, J1, site)
    for _ in range(50):
        mujoco.mj_step(model, bound)
    mujoco.mj_fwdPosition(model, bound)
    mujoco.mj_fwdVelocity(model, bound)
    mujoco.mj_fullM(model, bound, M2)
    mujoco.mj_jacSite(model, bound, J2, None, site)
    assert compiled.time == bound.time == pytest.approx(50 * model.opt.timestep)
    for name in ("qpos", "qvel", "qacc", "qfrc_bias", "site_xpos"):
        assert np.array_equal(getattr(compiled, name), getattr(bound, name)), name
    assert np.array_equal(M1, M2) and np.array_equal(J1, J2) and np.abs(M1).max() > 0.0 and np.abs(J1).max() > 0.0


def test_the_header_fields_read_what_the_binding_reads(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT on the warning below
    assert mujoco_calls.LAYOUT_PROBLEM is None
    model = mujoco.MjModel.from_xml_path(str(MODELS / "panda.xml"))
    data = mujoco.MjData(model)
    fields = mujoco_calls.DataFields(data)
    data.time = 0.125
    assert fields.time[0] == 0.125
    data.qpos[:] = model.jnt_range[:, 1] + 0.1 if model.njnt else data.qpos  # past every upper limit: nefc > 0
    mujoco.mj_forward(model, data)
    assert int(data.nefc) > 0 and int(fields.nefc[0]) == int(data.nefc)
    data.qvel[0] = 1e12  # past mjMAXVAL: MuJoCo warns and resets the state in its step
    mujoco.mj_step(model, data)
    warned = int(mujoco.mjtWarning.mjWARN_BADQVEL)
    assert data.warning[warned].number == 1 and fields.warning_number[warned] == 1
    assert [int(n) for n in fields.warning_number] == [w.number for w in data.warning]


def test_a_reset_in_the_first_step_stops_the_chunked_run_as_it_stops_the_per_step_run(tmp_path: Path,
                                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """A reset in the step from t = 0 does not show in the time (it advances by dt from the reference pose): both paths
    read MuJoCo's warnings there. The plant's true mass is made so small that the first input's acceleration is past
    MuJoCo's limit (BADQACC)."""
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT on a warning

    def tiny_mass():  # type: ignore[no-untyped-def]
        scenario = point_mass(mode="oracle")
        plant = scenario.loop.plant
        plant.model.body_mass[1:] *= 1e-12  # (the plant's copy only: the filter's and the nominal model are unchanged)
        mujoco.mj_setConst(plant.model, plant.data)
        return scenario

    ends: list[tuple[int, int]] = []
    advance = CompiledSteps.advance

    def noted(self, *args):  # type: ignore[no-untyped-def]
        out = advance(self, *args)
        ends.append(out[:2])
        return out

    monkeypatch.setattr(CompiledSteps, "advance", noted)
    (a, _), (b, loop) = _pair(0.5, tiny_mass)
    assert loop.chunk_refusal == "" and ends == [(0, chunk_kernel.PLANT)]  # (the chunk took the step and found the reset)
    for outcome in (a, b):
        assert outcome.status == "stopped" and outcome.steps == 0
        assert "MuJoCo reset the simulation at t=0.0000 s" in outcome.stop_reason and "BADQACC" in outcome.stop_reason
    assert a.stop_reason == b.stop_reason


def test_the_chunk_runs_as_plain_python_with_the_same_numbers() -> None:
    """The same chunk code under NUMBA_DISABLE_JIT=1 (MuJoCo through the binding) gives the per-step run's numbers."""
    script = (
        "import numpy as np\n"
        "from iclsafe.scenarios import paper_example, point_mass\n"
        "for make in (lambda: point_mass(mode='icl'), lambda: paper_example('icl')):\n"
        "    out = []\n"
        "    for chunked in (False, True):\n"
        "        loop = make().loop\n"
        "        loop.chunked = chunked\n"
        "        o = loop.run(0.12, keep_trace=True)\n"
        "        out.append((o.trace, loop.chunk_refusal, o.compiled_steps))\n"
        "    (a, _, _), (b, why, chunked) = out\n"
        "    assert why == '' and chunked > 100, (why, chunked)\n"
        "    for name in ('q', 'v', 'u', 'u_nom', 'h', 'psi', 'theta_con', 'theta_hat', 'theta_ub'):\n"
        "        assert np.array_equal(getattr(a, name), getattr(b, name)), name\n"
        "    print('same', a.steps)\n"
    )
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["same", "120", "same", "120"]
