"""The compiled hot path against its references, step by step over whole runs.

The paths run in lockstep: at every step of a real closed-loop run the rows (at every input the
filter builds them for), the filter's context, bounds and QP (scaled rows, skip test) are
computed by the compiled kernels and by the reference *on the same inputs*, and the worst
relative difference over the run is asserted <= 1e-12. (Two separate closed-loop runs would not
do: the QP solver's tolerance amplifies a 1e-16 difference in its data to ~1e-9 in its answer,
and the trajectories part.) The rows' reference evaluates every barrier through its own Python
methods (the path of a user's barrier) instead of the compiled formulas; the context, bounds and
QP have their Python path (that of a parameter set of the user's own). The dynamics' and the estimator's
steps have one source, compiled: the same source under ``NUMBA_DISABLE_JIT=1`` checks their
transcription (below) and MuJoCo's own step their maths (``tests/test_icl_identity.py``).

A mixed barrier set (built-in barriers plus a Python ``FunctionBarrier``) keeps the fused compiled
path, with the user's barrier evaluated by a per-row callback; its rows are checked against the
compiled rows of the same set built in. The row
kernels themselves are checked against the same code run as plain Python (``NUMBA_DISABLE_JIT=1``).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from conftest import acceptance_duration
from iclsafe.barriers import BarrierSet, FunctionBarrier, KeepOutDisk
from iclsafe.dynamics import ConstraintRows
from iclsafe.barriers.python_calls import PYTHON
from iclsafe.filter import SafetyFilter
from iclsafe.scenarios import light_arm, paper_example, point_mass, two_link_arm

TOLERANCE = 1e-12
MODEL_TOLERANCE = 1e-6  # the model rows' slope in u (a one-sided difference), see Lockstep.linearised
ROW_FIELDS = ("a", "phi", "c", "h", "psi", "y", "target", "remainder", "psi_next")


def relative_difference(x: Any, y: Any, floor: float = 0.0) -> float:
    """``max |x - y| / max(|x|, |y|, floor)`` over the array (0 for two zero arrays; inf if the finite entries differ in place).

    ``floor``: the size of the terms the array is added to, for arrays that are sums of
    cancelling terms (``c`` next to ``phi^T theta``): their round-off is relative to those terms.
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    assert x.shape == y.shape, (x.shape, y.shape)
    finite = np.isfinite(x)
    if not np.array_equal(finite, np.isfinite(y)) or not np.array_equal(x[~finite], y[~finite]):
        return float("inf")
    if not finite.any():
        return 0.0
    scale = max(float(np.abs(x[finite]).max()), float(np.abs(y[finite]).max()), floor)
    return 0.0 if scale == 0.0 else float(np.abs(x[finite] - y[finite]).max()) / scale


class Lockstep:
    """Wraps a run's row builder and filter so each compiled evaluation is repeated in NumPy and compared."""

    def __init__(self, scenario: Any, extra_builders: tuple[Any, ...] = ()) -> None:
        self.worst: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        loop = scenario.loop
        self.builder, self.filter = loop.row_builder, loop.safety_filter
        self.reference = loop.dynamics.bind(loop.barrier_sets, compiled=False)
        assert self.builder.compiled and not self.reference.compiled
        self.extra_builders = extra_builders
        loop.row_builder = self
        filt = self.filter
        self._build, self._context, self._linearised, self._step_context = filt.build, filt.context, filt._linearised, filt._context
        self._bound_args, self._last_args = filt._bound_args, None
        filt.build = self.build  # instance attributes: __call__ goes through them
        filt.context = self.context
        filt._linearised = self.linearised
        filt._context = self.step_context
        filt._bound_args = self.bound_args

    def note(self, key: str, value: float) -> None:
        self.worst[key] = max(self.worst.get(key, 0.0), value)
        self.calls[key] = self.calls.get(key, 0) + 1

    def __getattr__(self, name: str) -> Any:
        return getattr(self.builder, name)

    def prepare(self, context: Any) -> Any:
        return _LockstepStep(self, context)

    def step_arguments(self) -> None:
        """``None``: every step goes through :meth:`prepare`, whose builds are compared here (the filter's one-call
        step gives the same bits as that path: tests/test_filter.py checks it)."""
        return None

    def compare(self, label: str, rows: ConstraintRows, other: ConstraintRows, theta_ref: Any) -> None:
        self.note_rows(label, rows, other, theta_ref, self.dynamics.dt, self.note)

    @staticmethod
    def note_rows(label: str, rows: ConstraintRows, other: ConstraintRows, theta_ref: Any, dt: float, note: Any) -> None:
        # Round-off relative to the terms that cancel: c and the remainder are added to phi^T theta,
        # and psi, the target, psi_next and phi hold differences of barrier values divided by dt.
        floor_c = float(np.abs(other.phi).max(initial=0.0) * np.abs(theta_ref).max(initial=0.0))
        floor_h = float(np.abs(other.h).max(initial=0.0)) / dt
        for key in ROW_FIELDS:
            f = floor_c if key in ("c", "remainder") else floor_h if key in ("phi", "psi", "target", "psi_next") else 0.0
            note(f"{label}.{key}", relative_difference(getattr(rows, key), getattr(other, key), f))

    def context(self, *args: Any, **kwargs: Any) -> Any:
        compiled = self._context(*args, **kwargs)
        reference = SafetyFilter.context_reference(self.filter, *args, **kwargs)
        for key in ("theta_ref", "deviation", "deviation_norm", "theta_lower"):
            self.note(f"context.{key}", relative_difference(getattr(compiled, key), getattr(reference, key)))
        return compiled

    def bound_args(self, theta_hat: Any, theta_ub: float, transported: Any) -> Any:
        self._last_args = (theta_hat, theta_ub, transported)
        return self._bound_args(theta_hat, theta_ub, transported)

    def step_context(self, args: Any) -> Any:
        """The filter's per-step context (from its bound arguments) against the NumPy reference."""
        compiled = self._step_context(args)
        reference = SafetyFilter.context_reference(self.filter, *self._last_args)
        for key in ("theta_ref", "deviation", "deviation_norm", "theta_lower"):
            self.note(f"context.{key}", relative_difference(getattr(compiled, key), getattr(reference, key)))
        return compiled

    def linearised(self, rows: ConstraintRows, u_nom: Any, theta_hat: Any, theta_ub: float, transported: Any, names: Any, args: Any) -> Any:
        """The fused QP of one linearisation against :meth:`SafetyFilter.build` in NumPy, and its exact value at ``u_lin``."""
        problem, excess = self._linearised(rows, u_nom, theta_hat, theta_ub, transported, names, args)
        filt = self.filter
        kernel, filt._kernel = filt._kernel, None
        try:
            reference = SafetyFilter.build(filt, rows, u_nom, theta_hat, theta_ub, transported=transported)
        finally:
            filt._kernel = kernel
        self.note("qp.theta_con", relative_difference(problem.theta_con, reference.theta_con))
        for key in ("G", "b", "scale"):
            # the model rows hold the bound's slope in u, a one-sided difference over a 1e-7 relative step: the
            # two bounds' round-off (1e-16) shows in it at ~1e-9 (what the solver sees; every answer is checked exactly)
            self.note(f"model.{key}", relative_difference(getattr(problem, key), getattr(reference, key)) * TOLERANCE / MODEL_TOLERANCE)
        self.note("qp.unreachable", float(not np.array_equal(problem.unreachable, reference.unreachable)))
        if rows.u_lin is not None:
            exact = rows.a @ rows.u_lin + reference.theta_con + rows.c
            floor = float(np.abs(reference.theta_con).max(initial=0.0))
            self.note("qp.excess", relative_difference(excess, exact, floor))
        return problem, excess

    def build(self, rows: ConstraintRows, u_nom: Any, theta_hat: Any, theta_ub: float, **kwargs: Any) -> Any:
        problem = self._build(rows, u_nom, theta_hat, theta_ub, **kwargs)
        filt = self.filter
        kernel, filt._kernel = filt._kernel, None
        try:
            reference = SafetyFilter.build(filt, rows, u_nom, theta_hat, theta_ub, **kwargs)
        finally:
            filt._kernel = kernel
        for key in ("G", "h", "theta_con", "scale"):
            self.note(f"qp.{key}", relative_difference(getattr(problem, key), getattr(reference, key)))
        self.note("qp.unreachable", float(not np.array_equal(problem.unreachable, reference.unreachable)))
        candidate = np.clip(reference.u_nom, reference.lb, reference.ub)
        skip = bool(np.isfinite(reference.G).all() and not reference.unreachable.any() and (reference.G @ candidate <= reference.b).all())
        if problem.nominal_ok is not None:
            self.note("qp.nominal_ok", float(problem.nominal_ok != skip))
        return problem


class _LockstepStep:
    """One step's rows from the compiled builder, each evaluation repeated by the reference builders."""

    def __init__(self, check: Lockstep, context: Any) -> None:
        self.check, self.context = check, context
        self.step = check.builder.prepare(context)
        self.reference = check.reference.prepare(context)
        self.others = [b.prepare(context) for b in check.extra_builders]
        self.h, self.psi, self.target = self.step.h, self.step.psi, self.step.target

    def at(self, u: Any) -> ConstraintRows:
        rows = self.step.at(u)
        theta_ref = self.context.theta_ref
        self.check.compare("rows", rows, self.reference.at(u), theta_ref)
        for other in self.others:
            self.check.compare("mixed", rows, other.at(u), theta_ref)
        return rows


CASES = {
    "point_mass": (point_mass, acceptance_duration(60.0, 4.0)),
    "two_link_arm": (two_link_arm, acceptance_duration(60.0, 4.0)),
    "paper_example": (paper_example, acceptance_duration(30.0, 4.0)),
    "light_arm": (light_arm, acceptance_duration(30.0, 4.0)),
}


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("mode", ["icl", "robust", "oracle"])
def test_compiled_equals_reference_on_every_step_of_a_run(name: str, mode: str) -> None:
    build, duration = CASES[name]
    if mode != "icl":
        duration = min(duration, 3.0 if name == "point_mass" else 2.0)  # the other modes share every kernel but the bound's branch
    scenario = build(mode=mode)
    assert scenario.loop.safety_filter.compiled
    check = Lockstep(scenario)
    summary = scenario.run(duration).summary
    assert summary.status == "completed" and summary.barrier_violation_steps == 0
    assert check.builder.compiled and check.calls["rows.a"] >= summary.steps
    assert check.calls["context.theta_ref"] >= summary.steps and check.calls["qp.excess"] >= summary.steps and check.calls["model.G"] >= summary.steps
    bad = {key: value for key, value in check.worst.items() if value > TOLERANCE}
    assert not bad, bad


def _python_disk(disk: KeepOutDisk) -> FunctionBarrier:
    """The same keep-out disk, as a user-defined barrier (the Python path)."""
    return FunctionBarrier(
        disk.value, disk.gradient, dim=disk.dim, hessian=disk.hessian, name="python_" + disk.name,
        derivative_bounds=disk.derivative_bounds,
    )


@pytest.mark.parametrize("name", ["point_mass", "two_link_arm"])
def test_a_mixed_set_keeps_the_fused_path_and_gives_the_compiled_rows(name: str) -> None:
    """One disk of the set replaced by the same disk as a ``FunctionBarrier``: an affine set (point
    mass) and a chain (arm), in icl (unknown parameters: the callback's curvature on every step)."""
    scenario = {"point_mass": point_mass, "two_link_arm": two_link_arm}[name](mode="icl")
    loop = scenario.loop
    sets = list(loop.barrier_sets)
    (index,) = [i for i, s in enumerate(sets) if any(isinstance(b, KeepOutDisk) for b in s.barriers)]
    bset = sets[index]
    sets[index] = BarrierSet(
        barriers=[_python_disk(b) if isinstance(b, KeepOutDisk) else b for b in bset.barriers],
        coordinates=bset.coordinates, gamma=bset.gamma, lift_gain=bset.lift_gain, margin=bset.margin,
    )
    assert sum(isinstance(b, FunctionBarrier) for s in sets for b in s.barriers) == 1
    mixed_builder = loop.dynamics.bind(sets)
    assert loop.row_builder.compiled and not mixed_builder.compiled
    table = mixed_builder._fused
    assert table is not None and int((table.kind == PYTHON).sum()) == 1  # the fused path, one row called back into Python
    assert mixed_builder.step_arguments() is not None  # (the whole step compiled, the disk's methods called from it)
    check = Lockstep(scenario, extra_builders=(mixed_builder,))
    summary = scenario.run(acceptance_duration(60.0, 2.0)).summary
    assert summary.status == "completed" and check.calls["mixed.a"] >= summary.steps
    bad = {key: value for key, value in check.worst.items() if value > TOLERANCE}
    assert not bad, bad


def test_compiled_equals_reference_through_a_change_of_the_truth_and_its_self_check_reset() -> None:
    """The restart path: the point mass picks up a load at 8 s (certificate tight by then), the self-check fails and
    the estimator restarts; the rows and the filter's bookkeeping equal their Python path on every step through it."""
    from iclsafe.simulation import TruthChange

    scenario = point_mass(mode="icl")
    check = Lockstep(scenario)
    summary = scenario.run(9.0, changes=[TruthChange(8.0, "mass", 2.6)]).summary
    assert len(summary.certificate_resets) >= 1 and check.calls["rows.a"] >= summary.steps
    bad = {key: value for key, value in check.worst.items() if value > TOLERANCE}
    assert not bad, bad


_STEP_TRANSCRIPTION = """
import json, sys
import numpy as np
from iclsafe.scenarios import light_arm, payload, point_mass, two_link_arm
out = {}
for name, build in (("point_mass", point_mass), ("two_link_arm", two_link_arm), ("light_arm", light_arm), ("payload", payload)):
    loop = build(mode="icl").loop
    dyn, est = loop.dynamics, loop.estimator
    q0, v0 = loop.initial_state
    rng = np.random.default_rng(5)
    theta = est.theta_hat
    inverse, data = [], []
    for _ in range(5):
        q, v = q0 + rng.uniform(-0.2, 0.2, q0.size), rng.uniform(-1.0, 1.0, v0.size)
        dyn.update(q, v, 0.0)
        inverse.append(dyn.inverse_dynamics(rng.uniform(-3.0, 3.0, v0.size), theta).tolist())
        Y, z = dyn.icl_increment(rng.uniform(-1.0, 1.0, dyn.n_inputs), q, v + rng.uniform(-0.01, 0.01, v0.size))
        data.append((Y.tolist(), z.tolist()))
    out[name + "/dynamics"] = {"inverse": inverse, "data": data}
# the estimator's step (update, certificate, sample, self-check and its restart) on MuJoCo's data of random steps,
# the plant's mass changed at step 2500 to one far outside the certificate (the self-check restarts the estimator)
loop = point_mass(mode="icl").loop
plant, dyn, est = loop.plant, loop.dynamics, loop.estimator
est.reset()
history = []
for k in range(3000):
    if k == 2500:
        plant.set_true_parameter(0, 20.0)
    q, v = rng.uniform(-0.5, 0.5, 2), rng.uniform(-1.0, 1.0, 2)
    plant.data.qpos[:], plant.data.qvel[:] = q, v  # (plant.reset would undo the change of the truth)
    dyn.update(q, v, 0.0)
    applied = plant.step(rng.uniform(-5.0, 5.0, 2))
    event = est.update(*dyn.icl_increment(applied, *plant.state()))
    history.append([est.theta_hat.tolist(), est.theta_ub, bool(event.accepted), bool(event.reset)])
out["estimator"] = {"history": history, "resets": len(est.resets)}
json.dump(out, sys.stdout)
"""


def test_the_dynamics_and_estimator_kernels_equal_the_same_code_run_as_plain_python() -> None:
    """The transcription check of the one implementation of the dynamics' and the estimator's step: compiled against
    the same source under NUMBA_DISABLE_JIT=1, on random states of four models (inverse dynamics, ICL data; the payload
    arm's rigid-body form with its body regressor and update) and on
    3000 steps of MuJoCo's data whose truth changes at step 2500 (estimate, certificate, events, the self-check's
    restart)."""
    import json
    import os
    import subprocess
    import sys

    results = {}
    for jit in ("0", "1"):
        env = {**os.environ, "NUMBA_DISABLE_JIT": jit}
        done = subprocess.run([sys.executable, "-c", _STEP_TRANSCRIPTION], capture_output=True, text=True, env=env, timeout=600, check=True)
        results[jit] = json.loads(done.stdout)
    compiled, plain = results["0"], results["1"]
    assert compiled.keys() == plain.keys() and len(compiled) == 5
    worst = 0.0
    for key in ("point_mass/dynamics", "two_link_arm/dynamics", "light_arm/dynamics", "payload/dynamics"):
        for a, b in zip(compiled[key]["inverse"], plain[key]["inverse"]):
            worst = max(worst, relative_difference(a, b))
        for (Ya, za), (Yb, zb) in zip(compiled[key]["data"], plain[key]["data"]):
            worst = max(worst, relative_difference(Ya, Yb), relative_difference(za, zb))
    a, b = compiled["estimator"], plain["estimator"]
    assert len(a["history"]) == len(b["history"]) == 3000 and a["resets"] == b["resets"] >= 1
    for (theta_a, ub_a, *events_a), (theta_b, ub_b, *events_b) in zip(a["history"], b["history"]):
        assert events_a == events_b
        worst = max(worst, relative_difference(theta_a, theta_b), relative_difference(ub_a, ub_b))
    assert worst <= TOLERANCE, worst


_TRANSCRIPTION = """
import json, sys
import numpy as np
from iclsafe.scenarios import light_arm, paper_example, payload, point_mass, two_link_arm
out = {}
for name, build in (("point_mass", point_mass), ("two_link_arm", two_link_arm), ("paper_example", paper_example), ("light_arm", light_arm),
                    ("payload", payload)):
    for mode in ("robust", "icl", "oracle"):
        loop = build(mode=mode).loop
        dyn, filt, builder = loop.dynamics, loop.safety_filter, loop.row_builder
        q0, v0 = loop.initial_state
        rng = np.random.default_rng(3)
        rows = []
        for _ in range(5):
            q = q0 + rng.uniform(-0.2, 0.2, q0.size)
            v = rng.uniform(-1.0, 1.0, v0.size)
            dyn.update(q, v, 0.0)
            theta = loop.estimator.theta_hat
            step = builder.prepare(filt.context(theta, 0.3 * filt.parameter_set.diameter * rng.uniform()))
            u = np.clip(rng.uniform(-20.0, 20.0, dyn.n_inputs), dyn.u_lower, dyn.u_upper)
            r = step.at(u)
            rows.append({k: np.asarray(getattr(r, k)).tolist() for k in r._fields})
        out[f"{name}/{mode}"] = rows
json.dump(out, sys.stdout)
"""


def test_the_row_kernels_equal_the_same_code_run_as_plain_python() -> None:
    """The transcription check: the compiled row kernels against the same source with NUMBA_DISABLE_JIT=1,
    on random states, inputs and certificates of every scenario and mode, the payload arm's rigid-body rows included
    (<= 1e-12 relative)."""
    import json
    import os
    import subprocess
    import sys

    results = {}
    for jit in ("0", "1"):
        env = {**os.environ, "NUMBA_DISABLE_JIT": jit}
        done = subprocess.run([sys.executable, "-c", _TRANSCRIPTION], capture_output=True, text=True, env=env, timeout=600, check=True)
        results[jit] = json.loads(done.stdout)
    assert results["0"].keys() == results["1"].keys() and len(results["0"]) == 15
    worst: dict[str, float] = {}

    def note(key: str, value: float) -> None:
        worst[key] = max(worst.get(key, 0.0), value)

    for key, compiled in results["0"].items():
        for a, b in zip(compiled, results["1"][key]):
            rows_a, rows_b = (ConstraintRows(**{k: np.asarray(r[k]) for k in ConstraintRows._fields}) for r in (a, b))
            Lockstep.note_rows(key, rows_a, rows_b, np.full(rows_b.phi.shape[1], 50.0), 1e-3, note)
    bad = {key: value for key, value in worst.items() if value > TOLERANCE}
    assert not bad, bad
