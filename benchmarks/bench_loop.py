#!/usr/bin/env python3
"""The closed loop at the physics rate, against the cost of its irreducible library calls.

For each scenario (point mass, paper example, two-link arm, 7-joint arm, 7-joint arm with a payload), in one process:

- ``bare``: per step, only the library calls no implementation can avoid: ``mj_step`` on
  the plant (the Euler step for the paper form), one forward pass of the nominal model
  (``mj_forward``; ``Y(x, t)`` for the paper form), and one solve by the filter's own QP back end
  (the compiled projection by default) of a QP of the same size (replaying QPs recorded from a real run);
- ``full``: iclsafe's closed loop in icl mode, recording off;
- ``full_rec``: the same, every step recorded to an ``.rrd``;
- ``stages``: ``full`` split into nominal (model + controller), barrier rows, QP, plant,
  ICL (regressor + update), trace, compiled (the steps run as compiled chunks: every stage of
  them in one) and recording, from ``Trace.stage_seconds``.

Each number is the median over ``--repeats`` runs of microseconds per physics step; the
ratios are taken within this one run. Then the QP routes side by side on QPs recorded
from a real run: the compiled projection, ``qpsolvers.solve_problem(..., solver="piqp")``, the persistent PIQP
solver, and every other qpsolvers backend installed (daqp, quadprog, proxqp, clarabel, ...):
microseconds per solve and the worst constraint violation.

    python benchmarks/bench_loop.py --json out/bench.json
    python benchmarks/bench_loop.py --quick          # a smoke run (seconds)
"""

from __future__ import annotations

import argparse
import importlib
import json
import warnings
import platform
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any
from unittest import mock

import mujoco
import numpy as np
import piqp
import qpsolvers

from iclsafe.barriers import Barrier, BarrierSet, FunctionBarrier, HalfPlane
from iclsafe.dynamics import EulerLagrangeDynamics, RigidBodyDynamics
from iclsafe.filter import ProjectionQP, SafetyProblem
from iclsafe.plants import EulerPlant, MujocoPlant
from iclsafe.scenarios import Scenario, panda, paper_example, payload, point_mass, two_link_arm

SCENARIOS: dict[str, Callable[[], Scenario]] = {
    "point_mass": lambda: point_mass(mode="icl"),
    "paper_example": lambda: paper_example("icl"),
    "two_link_arm": lambda: two_link_arm(mode="icl"),
    "panda": lambda: panda(mode="icl"),
    "payload": lambda: payload(mode="icl"),  # (rows compiled; its nominal model and the chunk are Python per step)
}


def recorded_problems(scenario: Scenario, duration: float, every: int) -> list[SafetyProblem]:
    """Feasible QPs of a real run (every one the filter built and did not find infeasible), every ``every``-th one.
    The run takes the filter's Python loop (the compiled one gives the same answers but keeps its QPs inside)."""
    filt = scenario.loop.safety_filter
    seen: list[SafetyProblem] = []
    built: list[SafetyProblem] = []
    solve, linearised = filt._solve_tightened, filt._linearised

    def spy(problem: SafetyProblem, backoff: np.ndarray):  # type: ignore[no-untyped-def]
        x, status, infeasible = solve(problem, backoff)
        if not infeasible:
            seen.append(_kept(problem.tightened(backoff)))
        return x, status, infeasible

    def spy_built(*args, **kwargs):  # type: ignore[no-untyped-def]
        problem, excess = linearised(*args, **kwargs)
        built.append(_kept(problem))
        return problem, excess

    filt._solve_tightened = spy  # type: ignore[method-assign]
    filt._linearised = spy_built  # type: ignore[method-assign]
    filt._fused_step = filt._whole_step = lambda *args: None  # type: ignore[method-assign, assignment]
    try:
        scenario.run(duration)
    finally:
        del filt._solve_tightened, filt._linearised, filt._fused_step, filt._whole_step
    return (seen or built)[::every]  # (a short run may never need the solver: then the QPs it built)


def _kept(problem: SafetyProblem) -> SafetyProblem:
    """``problem`` with its own copy of the input box (a moving box is rewritten in place at the next step)."""
    return replace(problem, lb=problem.lb.copy(), ub=problem.ub.copy())


def bare_us(scenario: Scenario, problems: list[SafetyProblem], steps: int) -> float:
    """Microseconds per step of mj_step + nominal forward + one solve of a recorded QP by the filter's own back end."""
    loop = scenario.loop
    plant, dyn = loop.plant, loop.dynamics
    first = problems[0]
    backend = loop.safety_filter.spawn_backend()
    backend.setup(first.P)
    u = np.zeros(dyn.n_inputs)
    n_problems = len(problems)
    if isinstance(plant, MujocoPlant):
        assert isinstance(dyn, (EulerLagrangeDynamics, RigidBodyDynamics))
        pm, pd, nm, nd = plant.model, plant.data, dyn.model, dyn.data
        q0, v0 = plant.state()

        def one(k: int) -> None:
            p = problems[k % n_problems]
            mujoco.mj_step(pm, pd)
            mujoco.mj_forward(nm, nd)
            backend.solve(p.q, p.G, p.b, p.lb, p.ub)

        reset = lambda: plant.reset(q0, v0)  # noqa: E731
    else:
        assert isinstance(plant, EulerPlant)  # (its state is x alone)
        structure = dyn.structure  # type: ignore[attr-defined]
        x0 = plant.state()[0]

        def one(k: int) -> None:
            p = problems[k % n_problems]
            plant.step(u)  # the Euler step (evaluates Y(x, t) once)
            structure.evaluate(plant.state()[0], k * dyn.dt)  # the nominal model's forward pass: Y(x, t)
            backend.solve(p.q, p.G, p.b, p.lb, p.ub)

        reset = lambda: plant.reset(x0)  # noqa: E731
    reset()
    start = time.perf_counter()
    for k in range(steps):
        one(k)
    elapsed = time.perf_counter() - start
    reset()
    return elapsed / steps * 1e6


def loop_us(make: Callable[[], Scenario], duration: float, record_dir: Path | None, compiled: bool = True) -> tuple[float, dict[str, float]]:
    """Microseconds per step of a real run and its stages; ``compiled=False``: the rows' and the filter's kernels off
    (their Python path)."""
    scenario = make()
    if not compiled:
        scenario.loop.use_compiled(False)
    rrd = None if record_dir is None else record_dir / "bench.rrd"
    result = scenario.run(duration, rrd=rrd)
    n = result.trace.steps
    stages = {name: seconds / n * 1e6 for name, seconds in result.trace.stage_seconds.items()}
    total = result.summary.wall_time_s
    return total / n * 1e6, stages


_FAR_HALF_PLANE = 10.0  # [m] x <= 10: a barrier the point mass never comes near (its rows never bind)


def point_mass_plus_one(kind: str) -> Scenario:
    """The point mass (icl) with one more barrier in its set, ``x <= 10 m``: ``"none"`` (the set as
    shipped), ``"built-in"`` (a :class:`HalfPlane`) or ``"function"`` (the same as a :class:`FunctionBarrier`,
    evaluated in Python beside the compiled rows)."""
    module = importlib.import_module("iclsafe.scenarios.point_mass")  # the module (the package's name is the factory)

    if kind == "none":
        return point_mass(mode="icl")
    extra: Barrier = HalfPlane.from_coefficients([1.0, 0.0], -_FAR_HALF_PLANE, name="far")
    if kind == "function":
        extra = FunctionBarrier(lambda y: y[0] - _FAR_HALF_PLANE, lambda y: np.array([1.0, 0.0]), dim=2, name="far", linear=True)
    shipped = module.BarrierSet

    def plus_one(barriers: list[Barrier], **options: Any) -> BarrierSet:
        return shipped(barriers=[*barriers, extra], **options)

    with mock.patch.object(module, "BarrierSet", plus_one):
        return point_mass(mode="icl")


def qp_routes(problems: list[SafetyProblem], repeats: int) -> dict[str, dict[str, float]]:
    """Each QP route on the same recorded problems: median us per solve, worst violation, max |x - x_piqp|."""
    out: dict[str, dict[str, float]] = {}
    reference: list[np.ndarray] = []

    def persistent() -> list[np.ndarray]:
        p0 = problems[0]
        solver = piqp.DenseSolver()
        solver.settings.verbose = False
        G = np.asfortranarray(p0.G).copy()
        solver.setup(np.asfortranarray(p0.P), p0.q, None, None, G, None, p0.b, p0.lb, p0.ub)
        xs = []
        for p in problems:
            G[:] = p.G
            solver.update(c=p.q, G=G, h_u=p.b, x_l=p.lb, x_u=p.ub)
            solver.solve()
            xs.append(solver.result.x.copy())
        return xs

    def via_qpsolvers(name: str) -> Callable[[], list[np.ndarray]]:
        def run() -> list[np.ndarray]:
            xs = []
            for p in problems:
                sol = qpsolvers.solve_problem(qpsolvers.Problem(p.P, p.q, p.G, p.b, lb=p.lb, ub=p.ub), solver=name)
                xs.append(np.asarray(sol.x, dtype=float) if sol.found else np.full(p.q.size, np.nan))
            return xs

        return run

    def projection() -> list[np.ndarray]:
        backend = ProjectionQP()
        backend.setup(problems[0].P)
        xs = []
        for p in problems:
            x, _ = backend.solve(p.q, p.G, p.b, p.lb, p.ub)
            xs.append(x if x is not None else np.full(p.q.size, np.nan))
        return xs

    routes: dict[str, Callable[[], list[np.ndarray]]] = {"piqp_persistent": persistent, "projection": projection}
    for name in sorted(qpsolvers.available_solvers):
        routes[f"qpsolvers:{name}"] = via_qpsolvers(name)
    for label, run in routes.items():
        times, xs = [], []
        for _ in range(repeats):
            start = time.perf_counter()
            xs = run()
            times.append((time.perf_counter() - start) / len(problems) * 1e6)
        if label == "piqp_persistent":
            reference = xs
        violation = max(p.violation(x) if np.all(np.isfinite(x)) else np.inf for p, x in zip(problems, xs))
        diff = max(float(np.max(np.abs(x - r))) for x, r in zip(xs, reference))
        out[label] = {"us_per_solve": statistics.median(times), "worst_violation": float(violation), "max_diff_vs_piqp": diff}
    return out


def demo_wall_time(duration: float, record_dir: Path) -> float:
    """Wall time of the point-mass demo's run for ``duration`` s at 1 kHz with recording (build included)."""
    start = time.perf_counter()
    point_mass(mode="icl").run(duration, rrd=record_dir / "demo.rrd")
    return time.perf_counter() - start


_FIRST_RUNS = (
    "import time; t = time.perf_counter()\n"
    "from iclsafe.scenarios import paper_example, point_mass, two_link_arm\n"
    "for make in (point_mass, two_link_arm, paper_example): make(mode='icl').run(0.05)\n"
    "print(time.perf_counter() - t)\n"
)


def start_up_seconds(cache: Path) -> dict[str, float]:
    """Seconds from a fresh process to the first steps of the three scenarios: ``cold`` with an
    empty Numba cache (every kernel compiled, as on a fresh install), ``warm`` with it filled."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    out = {}
    for label in ("cold", "warm"):
        done = subprocess.run([sys.executable, "-c", _FIRST_RUNS], env=env, capture_output=True, text=True, check=True)
        out[label] = float(done.stdout.split()[-1])
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", metavar="PATH", help="write the results here")
    parser.add_argument("--duration", type=float, default=5.0, help="simulated seconds per full / full_rec run (default 5)")
    parser.add_argument("--repeats", type=int, default=5, help="runs per measurement; the median is reported (default 5)")
    parser.add_argument("--quick", action="store_true", help="a smoke run: 0.3 s runs, one repeat, no 60 s demo")
    parser.add_argument("--scenarios", nargs="+", choices=list(SCENARIOS), default=list(SCENARIOS))
    args = parser.parse_args(argv)
    warnings.filterwarnings("ignore")  # qpsolvers' conversion notices and solvers' iteration warnings
    duration, repeats = (0.3, 1) if args.quick else (args.duration, max(args.repeats, 1))
    steps = int(round(duration / 1e-3))
    results: dict[str, object] = {}
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        tmpdir = Path(tmp)
        for name in args.scenarios:
            make = SCENARIOS[name]
            problems = recorded_problems(make(), duration, every=max(steps // 500, 1))
            bares, full_runs, rec_runs, numpy_runs = [], [], [], []
            for _ in range(repeats):  # interleaved, so that drifts of the machine hit all alike
                bares.append(bare_us(make(), problems, steps))
                full_runs.append(loop_us(make, duration, None))
                rec_runs.append(loop_us(make, duration, tmpdir))
                numpy_runs.append(loop_us(make, duration, None, compiled=False))
            bare = statistics.median(bares)
            full = statistics.median(r[0] for r in full_runs)
            full_rec = statistics.median(r[0] for r in rec_runs)
            stages = {k: statistics.median(r[1][k] for r in full_runs) for k in full_runs[0][1]}
            stages["recording"] = statistics.median(r[1]["recording"] for r in rec_runs)
            full_numpy = statistics.median(r[0] for r in numpy_runs)
            numpy_stages = {k: statistics.median(r[1][k] for r in numpy_runs) for k in numpy_runs[0][1]}
            results[name] = {
                "bare_us": bare,
                "full_us": full,
                "full_rec_us": full_rec,
                "ratio_full_bare": full / bare,
                "ratio_rec_full": full_rec / full,
                "full_numpy_us": full_numpy,
                "ratio_numpy_full": full_numpy / full,
                "stages": stages,
                "stages_numpy": numpy_stages,
                "qp_routes": qp_routes(problems, repeats),
            }
        if "point_mass" in args.scenarios:
            plus: dict[str, list[float]] = {"none": [], "built-in": [], "function": []}
            for _ in range(repeats):
                for kind, runs in plus.items():
                    runs.append(loop_us(lambda: point_mass_plus_one(kind), duration, None)[0])  # noqa: B023 - called at once
            med = {kind: statistics.median(runs) for kind, runs in plus.items()}
            results["point_mass_plus_one_barrier"] = {
                **{f"{kind}_us": us for kind, us in med.items()},
                "ratio_function_none": med["function"] / med["none"],
                "ratio_function_builtin": med["function"] / med["built-in"],
            }
        if not args.quick:
            results["point_mass_demo_60s_rec_wall_s"] = demo_wall_time(60.0, tmpdir)
            cache = tmpdir / "numba_cache"
            cache.mkdir()
            results["start_up_s"] = start_up_seconds(cache)
    results["machine"] = {
        "python": platform.python_version(),
        "processor": platform.processor() or platform.machine(),
        "cpus": __import__("os").cpu_count(),
        "mujoco": mujoco.__version__,
        "piqp": getattr(piqp, "__version__", "?"),
        "numpy": np.__version__,
    }
    results["benchmark_wall_s"] = time.perf_counter() - started
    print_table(results)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
        print(f"results written to {args.json}")
    return 0


def print_table(results: dict[str, Any]) -> None:
    names = [k for k, v in results.items() if isinstance(v, dict) and "bare_us" in v]
    print(f"{'scenario':15s} {'bare us':>9s} {'full us':>9s} {'rec us':>9s} {'full/bare':>10s} {'rec/full':>9s} {'numpy us':>9s} {'numpy/full':>10s}")
    for name in names:
        r = results[name]
        print(
            f"{name:15s} {r['bare_us']:9.1f} {r['full_us']:9.1f} {r['full_rec_us']:9.1f} {r['ratio_full_bare']:10.2f} {r['ratio_rec_full']:9.3f}"
            f" {r['full_numpy_us']:9.1f} {r['ratio_numpy_full']:10.2f}"
        )
    print("\nstages of full (us per step):")
    stage_names = list(results[names[0]]["stages"]) if names else []
    print(f"{'scenario':15s} " + " ".join(f"{s:>12s}" for s in stage_names))
    for name in names:
        st = results[name]["stages"]
        print(f"{name:15s} " + " ".join(f"{st[s]:12.1f}" for s in stage_names))
    print("stages of full with the rows' and the filter's kernels off (their Python path):")
    for name in names:
        st = results[name]["stages_numpy"]
        print(f"{name:15s} " + " ".join(f"{st.get(s, float('nan')):12.1f}" for s in stage_names))
    print("\nQP routes on recorded QPs (us per solve | worst violation | max |x - x_piqp|):")
    for name in names:
        for route, r in results[name]["qp_routes"].items():
            print(f"  {name:15s} {route:22s} {r['us_per_solve']:9.1f}  {r['worst_violation']:9.2e}  {r['max_diff_vs_piqp']:9.2e}")
    if "point_mass_plus_one_barrier" in results:
        p: dict[str, float] = results["point_mass_plus_one_barrier"]
        print(f"\npoint mass with one more barrier (x <= 10 m), us per step: shipped set {p['none_us']:.1f}, "
              f"+ a HalfPlane {p['built-in_us']:.1f}, + a FunctionBarrier {p['function_us']:.1f}; "
              f"FunctionBarrier / shipped {p['ratio_function_none']:.3f}, / HalfPlane {p['ratio_function_builtin']:.3f}")
    if "point_mass_demo_60s_rec_wall_s" in results:
        wall = results["point_mass_demo_60s_rec_wall_s"]
        beside = ""
        if "point_mass" in results:  # the demo's 60000 steps at the point mass's bare cost
            bare_s = 60000 * results["point_mass"]["bare_us"] * 1e-6
            beside = f" (60000 x bare: {bare_s:.2f} s)"
        print(f"\npoint-mass demo, 60 s at 1 kHz with recording: {wall:.2f} s wall{beside}")
    if "start_up_s" in results:
        su = results["start_up_s"]
        print(f"start-up to the first steps of all three scenarios: {su['cold']:.1f} s cold (kernels compiled), {su['warm']:.1f} s warm (cached)")
    print(f"benchmark wall time: {results['benchmark_wall_s']:.1f} s")


if __name__ == "__main__":
    sys.exit(main())
