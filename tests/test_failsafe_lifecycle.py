"""Issue 9, in-process: restartable runs, streamed traces, every stop an outcome, faults counted."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from conftest import REPO
from iclsafe import ConfigurationError, FaultError, ModelError, UnsafeInitialStateError
from iclsafe.scenarios import PointMassConfig, paper_example, point_mass
from iclsafe.simulation import RunAggregates, RunSummary, StopRequest, write_json


def comparable(summary: RunSummary) -> dict:
    out = summary.to_dict()
    out.pop("wall_time_s")
    out.pop("us_per_step")
    return out


def test_issue_repro_second_run_is_a_fresh_run() -> None:
    """The issue's command: the second run printed '1280 854' (left-over state, clock restarted)."""
    code = (
        "from iclsafe.scenarios import paper_example as p; s=p(); s.run(7.0); r=s.run(7.0).summary; "
        "print(r.bound_violation_steps, r.barrier_violation_steps)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=REPO)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["0", "0"]


def test_two_runs_of_one_scenario_give_the_same_summary() -> None:
    scenario = paper_example()
    first = scenario.run(3.0)
    # Leave the plant and the estimator somewhere else: the next run must not care.
    scenario.loop.plant.reset(np.array([1.0, 1.0]))
    scenario.loop.estimator.update(np.ones((2, 4)), np.ones(2))
    second = scenario.run(3.0)
    assert comparable(first.summary) == comparable(second.summary)
    np.testing.assert_array_equal(first.trace.u, second.trace.u)
    assert second.summary.steps == 3000 and second.summary.status == "completed"


def test_the_loop_resets_the_filter_when_it_can(monkeypatch: pytest.MonkeyPatch) -> None:
    scenario = paper_example()
    calls: list[int] = []
    monkeypatch.setattr(scenario.loop.safety_filter, "reset", lambda: calls.append(1), raising=False)
    scenario.run(0.1)
    scenario.run(0.1)
    assert len(calls) == 2


def test_streamed_run_equals_kept_run_whatever_the_chunks() -> None:
    """The running aggregates over chunks (any size) give the summary of the whole trace, value for value."""
    scenario = point_mass()
    kept = scenario.run(2.5, keep_trace=True)
    assert kept.has_trace and kept.trace.steps == 2500
    whole = RunSummary.from_trace(
        kept.trace, scenario="point_mass", mode="icl", dt=0.001, theta_names=("mass", "damping_x", "damping_y"),
        theta_true=scenario.theta_true, theta_hat_final=np.array(kept.summary.theta_hat_final),
        theta_ub_final=kept.summary.theta_bound_final, wall_time_s=kept.summary.wall_time_s, recording=None,
        lambda_min_final=kept.summary.lambda_min_final,
    )
    assert comparable(whole) == {**comparable(kept.summary), "requested_duration": 2.5}
    for chunk in (1, 37, 100, 999, 2500, 10_000):
        streamed = scenario.run(2.5, keep_trace=False, chunk_steps=chunk)
        assert not streamed.has_trace
        assert comparable(streamed.summary) == comparable(kept.summary), chunk
    with pytest.raises(ConfigurationError, match="trace was not kept"):
        streamed.trace  # noqa: B018


def test_a_streamed_run_holds_one_chunk() -> None:
    scenario = point_mass()
    seen: list[tuple[int, int, int]] = []

    class Spy:
        def write(self, trace, start, stop):  # type: ignore[no-untyped-def]
            seen.append((trace.capacity, trace.first_step + start, trace.first_step + stop))

        def close(self) -> None:
            pass

    outcome = scenario.loop.run(2.0, sinks=[Spy()], chunk_steps=300)
    assert outcome.trace is None and outcome.status == "completed" and outcome.steps == 2000
    assert {c for c, _, _ in seen} == {300}
    assert [(a, b) for _, a, b in seen] == [(a, min(a + 300, 2000)) for a in range(0, 2000, 300)]


@pytest.mark.parametrize(("duration", "steps"), [(np.float32(0.25), 250), (np.int64(1), 1000), (np.float64(0.5), 500)])
def test_numpy_durations_run(duration, steps: int) -> None:  # type: ignore[no-untyped-def]
    assert paper_example().run(duration).summary.steps == steps


@pytest.mark.parametrize("duration", [True, np.bool_(True)])
def test_bool_duration_refused(duration) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ConfigurationError, match="duration must be positive and finite, got"):
        paper_example().run(duration)


def test_solver_none_lists_the_valid_solvers() -> None:
    with pytest.raises(ConfigurationError, match=r"solver must be the name of a QP solver, got None; valid: \['projection', 'piqp'"):
        point_mass(solver=None)  # type: ignore[arg-type]
    with pytest.raises(ConfigurationError, match="solver must be the name"):
        paper_example(solver=3)  # type: ignore[arg-type]


@pytest.mark.parametrize("q", [(math.nan, 0.45), (0.0, math.inf)])
def test_non_finite_initial_state_refused(q) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ConfigurationError, match=r"initial_q must be finite, got \["):
        point_mass(config=replace(PointMassConfig(), initial_q=q))
    with pytest.raises(ConfigurationError, match="initial state must be finite"):
        paper_example().loop.set_initial_state(np.array(q))


def test_three_joint_model_gets_a_model_error(tmp_path: Path) -> None:
    text = (REPO / "models" / "point_mass.xml").read_text()
    text = text.replace('<joint name="y" type="slide" axis="0 1 0" damping="0.3"/>',
                        '<joint name="y" type="slide" axis="0 1 0" damping="0.3"/><joint name="z" type="slide" axis="0 0 1"/>')
    text = text.replace('<motor name="fy" joint="y" gear="1" ctrlrange="-20 20"/>',
                        '<motor name="fy" joint="y" gear="1" ctrlrange="-20 20"/><motor name="fz" joint="z" gear="1" ctrlrange="-20 20"/>')
    path = tmp_path / "three.xml"
    path.write_text(text)
    with pytest.raises(ConfigurationError, match=r"initial_q has 2 values \[0.0, 0.45\] but the model has nq=3"):
        point_mass(path)
    scenario = point_mass(path, config=replace(PointMassConfig(), initial_q=(0.0, 0.45, 0.0)))
    rrd = tmp_path / "three.rrd"
    with pytest.raises(ModelError, match=r"the nominal controller ComputedTorque does not fit the model \(nq=3, nv=3, 3 inputs"):
        scenario.run(1.0, rrd=rrd)
    assert not rrd.exists() and not (tmp_path / ".three.rrd.partial").exists()


def test_a_run_stopped_before_its_first_step_leaves_the_recording_and_has_no_nan(tmp_path: Path) -> None:
    rrd = tmp_path / "keep.rrd"
    rrd.write_bytes(b"previous recording")
    stop = StopRequest()
    stop.request("test")
    result = point_mass().run(1.0, rrd=rrd, stop=stop)
    s = result.summary
    assert (s.status, s.stop_reason, s.steps, s.stopped_at) == ("interrupted", "test", 0, {"time": 0.0, "step": 0})
    assert s.max_barrier is None and s.theta_error_initial is None and s.us_per_step is None
    assert s.null_reasons["max_barrier"] == "no step ran" and s.recording is None and "untouched" in s.null_reasons["recording"]
    assert s.theta_hat_initial == [2.0, 0.75, 0.75]
    assert rrd.read_bytes() == b"previous recording"
    assert list(tmp_path.iterdir()) == [rrd]
    js = tmp_path / "s.json"
    write_json(s.to_dict(), js)
    json.loads(js.read_text(), parse_constant=lambda c: pytest.fail(f"JSON holds {c}"))


def test_a_stop_request_ends_the_run_at_a_step_boundary() -> None:
    scenario = point_mass()
    stop = StopRequest()

    class StopAfterFirstChunk:
        def write(self, trace, start, stop_row):  # type: ignore[no-untyped-def]
            stop.request("enough")

        def close(self) -> None:
            pass

    agg = RunAggregates(0.001, scenario.theta_true)
    outcome = scenario.loop.run(5.0, sinks=[agg, StopAfterFirstChunk()], chunk_steps=700, stop=stop)
    assert (outcome.status, outcome.stop_reason, outcome.steps, agg.steps) == ("interrupted", "enough", 700, 700)
    assert outcome.error is None


def test_a_mid_run_error_keeps_the_run_so_far(tmp_path: Path) -> None:
    """A ModelError in the plant mid-run: recording finalised up to that step, error.result has the summary."""
    scenario = point_mass()
    plant = scenario.loop.plant
    real_step = plant.step

    def step(u):  # type: ignore[no-untyped-def]
        if plant.time >= 1.2345 - 1e-9:
            raise ModelError("constraint forces became active (injected)")
        return real_step(u)

    plant.step = step  # type: ignore[method-assign]
    rrd = tmp_path / "stopped.rrd"
    with pytest.raises(ModelError, match="injected") as err:
        scenario.run(3.0, rrd=rrd)
    s = err.value.result.summary
    assert (s.status, s.steps, s.stopped_at) == ("stopped", 1235, {"time": 1.235, "step": 1235})
    assert s.stop_reason == "constraint forces became active (injected)" and s.recording == str(rrd)
    from iclsafe.recording import read_columns

    assert read_columns(rrd, ["/barriers/max_h"])["index"].tolist() == list(range(1235))


def test_non_finite_state_stops_the_run() -> None:
    scenario = paper_example()
    plant = scenario.loop.plant
    real_step = plant.step

    def step(u):  # type: ignore[no-untyped-def]
        applied = real_step(u)
        if plant._k == 500:
            plant._x = np.array([math.nan, 0.0])
        return applied

    plant.step = step  # type: ignore[method-assign]
    with pytest.raises(FaultError, match=r"non-finite measured state q=\[nan, 0.0\]") as err:
        scenario.run(2.0)
    s = err.value.result.summary
    assert (s.status, s.steps, s.stopped_at) == ("stopped", 500, {"time": 0.5, "step": 500})
    # The fault happened during step 499 (its input gave the NaN state); only that step is marked.
    assert s.first_fault == {"time": 0.499, "step": 499, "cause": "non-finite measured state q=[nan, 0.0], v=[] after the step"}
    assert s.fault_steps == 1
    # The NaN state's data increment was refused by the estimator too: never NaN.
    assert all(math.isfinite(x) for x in s.theta_hat_final) and s.theta_bound_final is not None


def test_mujoco_reset_after_a_bad_state_is_a_fault(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT on a warning
    scenario = point_mass()
    plant = scenario.loop.plant
    real_step = plant.step

    def step(u):  # type: ignore[no-untyped-def]
        if plant.time >= 0.3 - 1e-9:
            plant.data.qvel[0] = math.nan  # MuJoCo would silently reset to the reference pose
        return real_step(u)

    plant.step = step  # type: ignore[method-assign]
    with pytest.raises(FaultError, match=r"MuJoCo reset the simulation at t=0.3000 s .*BADQVEL") as err:
        scenario.run(1.0)
    assert err.value.result.summary.steps == 300
    with pytest.raises(FaultError, match="non-finite input"):
        plant.step = real_step  # type: ignore[method-assign]
        plant.step(np.array([math.nan, 0.0]))


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_injected_data_faults_are_all_counted_in_the_loop(seed: int) -> None:
    """NaN/inf injected into the ICL data at random steps of a closed loop: every one counted, nothing NaN."""
    rng = np.random.default_rng(seed)
    scenario = point_mass()
    n = 2000
    faulty = set(rng.choice(n, size=25, replace=False).tolist())
    dyn = scenario.loop.dynamics
    real = dyn.icl_increment
    counter = {"k": 0}

    def icl_increment(u, q, v):  # type: ignore[no-untyped-def]
        Y, z = real(u, q, v)
        k = counter["k"]
        counter["k"] += 1
        if k in faulty:
            Y = Y.copy()
            Y.flat[int(rng.integers(Y.size))] = rng.choice([math.nan, math.inf, -math.inf])
        return Y, z

    dyn.icl_increment = icl_increment  # type: ignore[method-assign]
    result = scenario.run(n * 0.001, keep_trace=True)
    s = result.summary
    assert s.status == "completed"
    assert s.fault_steps == len(faulty) == s.rejected_increments
    assert np.flatnonzero(result.trace.fault[: result.trace.steps]).tolist() == sorted(faulty)
    assert s.first_fault == {"time": min(faulty) * 0.001, "step": min(faulty), "cause": s.first_fault["cause"]}
    assert "non-finite ICL data" in s.first_fault["cause"]
    assert s.bound_violation_steps == 0 and s.barrier_violation_steps == 0
    assert np.isfinite(result.trace.theta_hat[:n]).all() and np.isfinite(result.trace.theta_ub[:n]).all()


class _FaultyFilter:
    """Wraps a filter; its result reports a fault on the given calls (1-based)."""

    def __init__(self, inner, faulty_calls):  # type: ignore[no-untyped-def]
        self.inner, self.faulty_calls, self.calls = inner, set(faulty_calls), 0

    def __call__(self, *args):  # type: ignore[no-untyped-def]
        from dataclasses import replace

        self.calls += 1
        result = self.inner(*args)
        return replace(result, fault="non-finite bound on row 'B1'") if self.calls in self.faulty_calls else result

    def __getattr__(self, name):  # type: ignore[no-untyped-def]
        return getattr(self.inner, name)


def test_filter_faults_are_read_from_the_result_when_present() -> None:
    """FilterResult.fault (None = no fault): the loop counts it and records it."""
    scenario = paper_example()
    scenario.loop.safety_filter = _FaultyFilter(scenario.loop.safety_filter, (11, 12, 40))  # type: ignore[assignment]
    result = scenario.run(0.1, keep_trace=True)
    s = result.summary
    assert s.fault_steps == 3 and s.first_fault == {"time": 0.01, "step": 10, "cause": "non-finite bound on row 'B1'"}
    assert np.flatnonzero(result.trace.fault[:100]).tolist() == [10, 11, 39]


def test_unsafe_start_still_refused_before_any_file(tmp_path: Path) -> None:
    rrd = tmp_path / "x.rrd"
    with pytest.raises(UnsafeInitialStateError):
        point_mass(config=replace(PointMassConfig(), initial_q=(0.0, 0.05))).run(1.0, rrd=rrd)
    assert list(tmp_path.iterdir()) == []


def test_a_duration_beyond_memory_is_refused_with_the_estimate(tmp_path: Path) -> None:
    rrd = tmp_path / "big.rrd"
    with pytest.raises(ConfigurationError, match=r"duration 1e\+09 s \(1000000000000 steps\) needs about .* of memory"):
        point_mass().run(1e9, rrd=rrd)
    with pytest.raises(ConfigurationError, match=r"keep_trace=False streams the trace instead"):
        point_mass().run(1e7, keep_trace=True)
    assert list(tmp_path.iterdir()) == []


def test_euler_plant_refuses_a_step_into_a_non_finite_state() -> None:
    plant = paper_example().loop.plant
    x0 = plant.state()[0]
    with pytest.raises(FaultError, match=r"non-finite state x=\[nan, nan\] after the step at t=0.0000 s"):
        plant.step(np.array([math.nan, 0.0]))
    np.testing.assert_array_equal(plant.state()[0], x0)  # not applied
    assert plant.time == 0.0


def test_an_unexpected_error_mid_run_still_keeps_the_run_so_far(tmp_path: Path) -> None:
    scenario = paper_example()
    plant = scenario.loop.plant
    real = plant.step
    calls = {"n": 0}

    def step(u):  # type: ignore[no-untyped-def]
        calls["n"] += 1
        if calls["n"] == 101:  # one call per step: step 100
            raise RuntimeError("boom\n  second line")
        return real(u)

    plant.step = step  # type: ignore[method-assign]
    rrd = tmp_path / "bug.rrd"
    with pytest.raises(RuntimeError, match="boom") as err:
        scenario.run(1.0, rrd=rrd)
    s = err.value.result.summary  # type: ignore[attr-defined]
    assert (s.status, s.stop_reason, s.steps) == ("stopped", "RuntimeError: boom second line", 100)
    from iclsafe.recording import read_columns

    assert read_columns(rrd, ["/barriers/max_h"])["index"].tolist() == list(range(100))


def test_a_recording_beyond_the_free_disk_is_refused_with_the_estimate(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import shutil as real_shutil

    from iclsafe.scenarios import scenario as scenario_module

    usage = real_shutil.disk_usage(tmp_path)
    monkeypatch.setattr(scenario_module.shutil, "disk_usage", lambda path: usage._replace(free=1_000_000))
    rrd = tmp_path / "x.rrd"
    with pytest.raises(ConfigurationError, match=r"the recording of 60 s \(60000 steps\) needs about .* B per step and 262 kB of header\), more than the 1 MB free"):
        point_mass().run(60.0, rrd=rrd)
    assert list(tmp_path.iterdir()) == []
    point_mass().run(0.5, rrd=rrd)  # 500 steps fit
    assert rrd.exists()
