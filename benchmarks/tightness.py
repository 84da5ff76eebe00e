#!/usr/bin/env python3
"""How tight the rows are against MuJoCo's true step, per barrier type and model, and how often the
filter calls a step infeasible that is not.

For every row of every step of a run (the rows the filter built at the input it applied), with
``V = s (psi' - target)`` the true value of the row's condition after MuJoCo's step (``psi'`` read at
the next state, ``s`` the true mass) and ``R_lin = a^T u + phi^T theta_true + c - remainder`` the row's
value at the true parameters without its remainder:

- the **true one-step remainder** is ``|V - R_lin|``: what the row's linear part leaves out of the
  true step (second order in the input and the parameters);
- the **ratio** is ``remainder / |V - R_lin|`` (1 is as tight as can be; below 1 where the true
  step falls below the linear part, which needs no remainder), over the rows whose true remainder
  is at least ``1e-9`` of the row's scale; rows with both below it are counted as **exact**;
- **unsound** counts the rows whose claim at the true parameters is below the true step,
  ``V > a^T u + phi^T theta_true + c`` (beyond ``1e-9`` of the row's scale and beyond the rounding of ``psi``,
  ``4 eps_mach s (|h| + |h'|) / dt``, which matters only for a barrier of large ``|h|`` such as a joint speed limit,
  ``h ~ -w / eps_tilt``): it must be 0;
- the **conservatism** is ``(a^T u + theta_con + c - V) / s``: how far above the true step the
  bound the filter used lies, in the units of ``psi`` (the parameter bound included).

**False infeasibility**: on every step the filter calls infeasible, :mod:`iclsafe.feasibility`
searches the actuator box with MuJoCo's own step for an input meeting every target under the
true parameters; a step where it finds one (margin >= 0) is falsely infeasible.

**Against the box** (:mod:`iclsafe.box_feasibility`): the mode's box is ``Theta`` for robust, for icl the box its
certificate allows, ``[max(lower, p - theta_UB), min(upper, p + theta_UB)]`` with ``p = proj_Theta(theta_hat)``
(``Theta`` on a step with an unusable estimate), the truth alone for oracle. Its models are the box's vertices,
``--samples`` random points inside and the truth (the payload form: consistent payloads, see the module).

- **box false** counts the infeasible steps where the box oracle finds ONE input meeting every target for every
  model of the box at once: the rows there are looser than the box itself, not only than the truth;
- the **box ratio** of a row is ``(used - V) / (W - V)`` at the input the filter applied, with ``used = a^T u +
  theta_con + c`` the bound the filter used, ``V = w_true (psi'_true - target)`` the truth's true value and ``W =
  max_k w_k (psi'_k - target)`` the true worst over the box's models (each stepped by MuJoCo); ``w`` is the mass
  ``s`` for the total-mass rows (they are multiplied by it) and 1 for the payload form. 1: the row is exactly as
  tight as the box; above 1 it claims more spread than the box has. Rows with ``W - V`` below ``1e-9`` of their
  scale are counted as **box-exact** (the box adds nothing there, e.g. oracle). **<box** counts rows with ``used <
  W``: for robust a row below the true worst of ``Theta`` (unsound); for icl the bound covers the certificate's
  ball within Theta (or the transported set), which is smaller than its bounding box, so it may be below.

The same script measures an older checkout (``PYTHONPATH=that/checkout``): its rows followed the
continuous lifting ``psi = hdot + lambda h`` and were scaled ``s (psi' - target) / (dt (1 + lambda dt))``;
the script reads which one it runs on.

    python benchmarks/tightness.py --json out/tightness.json
    python benchmarks/tightness.py --quick --modes robust icl --json out/tightness_quick.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

import iclsafe
from iclsafe.barriers import HalfPlane, JointPositions, KeepOutDisk, Parabola

try:
    from iclsafe.barriers import JointSpeedLimit
except ImportError:  # an older checkout without speed limits
    JointSpeedLimit = None  # type: ignore[assignment,misc]
from iclsafe.dynamics import ConstraintRows
from iclsafe.scenarios import Scenario, light_arm, point_mass, two_link_arm

try:
    from iclsafe.scenarios import payload
except ImportError:  # an older checkout without the payload form
    payload = None  # type: ignore[assignment]

try:
    from iclsafe.scenarios import panda
except ImportError:  # an older checkout without the 7-joint arm
    panda = None  # type: ignore[assignment]

sys.path.insert(0, str(Path(__file__).resolve().parent))
from feasibility_oracle import box_oracle_for, oracle_for  # noqa: E402  (the oracle, or a copy for an older checkout)

NEW_ROWS = "psi_next" in ConstraintRows._fields
MODELS: dict[str, Callable[[str], Scenario]] = {
    "point_mass": lambda mode: point_mass(mode=mode),
    "two_link_arm": lambda mode: two_link_arm(mode=mode),
    "light_arm_20ms": lambda mode: light_arm(mode=mode),
}
if panda is not None:
    MODELS["panda"] = lambda mode: panda(mode=mode)
if payload is not None:
    MODELS["payload"] = lambda mode: payload(mode=mode)
try:
    from iclsafe.scenarios import gen3

    MODELS["gen3"] = lambda mode: gen3(mode=mode)
except ImportError:  # an older checkout without the arm that ships no armature
    pass


def barrier_kinds(scenario: Scenario) -> list[str]:
    """The type of each row: half-plane (task space), joint limit, joint speed, disk/sphere, parabola, other."""
    kinds = []
    for bset in scenario.loop.barrier_sets:
        for b in bset.barriers:
            if JointSpeedLimit is not None and isinstance(b, JointSpeedLimit):
                kinds.append("joint speed")
            elif isinstance(bset.coordinates, JointPositions) and isinstance(b, HalfPlane):
                kinds.append("joint limit")
            elif isinstance(b, HalfPlane):
                kinds.append("half-plane")
            elif isinstance(b, KeepOutDisk):
                kinds.append("disk/sphere")
            elif isinstance(b, Parabola):
                kinds.append("parabola")
            else:
                kinds.append("other")
    return kinds


def measure(name: str, mode: str, duration: float, check_infeasible: int, samples: int = 4) -> dict[str, Any]:
    """One run: per-row remainders, conservatism, the false-infeasible counts (truth and box) and the box ratio."""
    scenario = MODELS[name](mode)
    loop = scenario.loop
    filt = loop.safety_filter
    lifts = np.array([s.lift_gain for s in loop.barrier_sets for _ in s.barriers])
    dt = loop.dynamics.dt
    steps: list[tuple[Any, ...]] = []
    call = filt.__call__

    def spy(rows, u_nom, theta_hat, theta_ub, transported=None):  # type: ignore[no-untyped-def]
        q, v = loop.plant.state()
        result = call(rows, u_nom, theta_hat, theta_ub, transported)
        steps.append((result.rows, result.u.copy(), result.theta_con.copy(), bool(result.infeasible), q, v, loop.plant.true_theta(),
                      np.array(theta_hat, dtype=float), float(theta_ub)))
        return result

    loop.safety_filter = _Calls(filt, spy)  # type: ignore[assignment]
    started = time.perf_counter()
    try:
        summary = scenario.run(duration).summary
    except iclsafe.IclSafeError as err:  # a run that stopped (e.g. at a joint limit after infeasible steps): what ran counts
        summary = err.result.summary  # type: ignore[attr-defined]
    wall = time.perf_counter() - started
    kinds = barrier_kinds(scenario)
    ratios: dict[str, list[float]] = {k: [] for k in set(kinds)}
    conservatism: dict[str, list[float]] = {k: [] for k in set(kinds)}
    exact = {k: 0 for k in set(kinds)}
    counted = {k: 0 for k in set(kinds)}
    unsound = {k: 0 for k in set(kinds)}
    worst_unsound = {k: 0.0 for k in set(kinds)}
    rigid = bool(getattr(loop.plant, "uncertain_bodies", None))  # the payload form's rows are not multiplied by a mass
    for (rows, u, theta_con, _, _, _, theta, *_), (after, *_) in zip(steps, steps[1:]):
        s = 1.0 if rigid else float(theta[0])
        scale = 1.0 if NEW_ROWS else dt * (1.0 + lifts * dt)
        V = s * (after.psi - rows.target) / scale
        R = rows.a @ u + rows.phi @ theta + rows.c
        R_lin = R - rows.remainder
        true = np.abs(V - R_lin)
        # beyond 1e-9 of the row's scale and beyond the rounding of psi itself, which is computed from h now and next:
        # a few ulps of |h| over dt (1e-13 for a barrier of order 1; ~1e-9 of a speed limit's row, whose h is -w/eps)
        rounding = s * 4.0 * np.finfo(float).eps * (np.abs(rows.h) + np.abs(after.h)) / dt / scale
        size = 1e-9 * (1.0 + np.abs(V) + np.abs(R)) + rounding
        used = R + (theta_con - rows.phi @ theta)
        for i, kind in enumerate(kinds):
            counted[kind] += 1
            if V[i] - R[i] > size[i]:  # the row's claim at the true parameters is below the true step
                unsound[kind] += 1
                worst_unsound[kind] = max(worst_unsound[kind], float((V[i] - R[i]) / (1.0 + abs(V[i]))))
            conservatism[kind].append(float((used[i] - V[i]) * np.broadcast_to(scale, V.shape)[i]) / s)
            if true[i] <= size[i] and rows.remainder[i] <= size[i]:
                exact[kind] += 1
            elif true[i] > size[i]:
                ratios[kind].append(float(rows.remainder[i] / true[i]))
    infeasible = [k for k, step in enumerate(steps) if step[3]]
    false = 0
    checked = 0
    if infeasible and check_infeasible:
        oracle = oracle_for(loop)
        for k in infeasible[:check_infeasible]:
            _, u, _, _, q, v, *_ = steps[k]
            checked += 1
            false += int(oracle.check(q, v, u).feasible)
    box_started = time.perf_counter()
    box = measure_box(scenario, mode, steps, kinds, infeasible[:check_infeasible], samples)
    out: dict[str, Any] = {
        "model": name, "mode": mode, "steps": summary.steps, "status": summary.status,
        "infeasible_steps": summary.infeasible_steps, "barrier_violation_steps": summary.barrier_violation_steps,
        "false_infeasible": false, "infeasible_checked": checked, "wall_s": wall, "per_type": {},
        "box_false_infeasible": box["false"], "box_checked": box["checked"], "box_models": box["models"],
        "box_wall_s": time.perf_counter() - box_started,
    }
    for kind in sorted(set(kinds)):
        r = np.array(ratios[kind]) if ratios[kind] else np.array([np.nan])
        c = np.array(conservatism[kind])
        out["per_type"][kind] = {
            "rows": counted[kind], "exact": exact[kind], "unsound": unsound[kind], "worst_unsound": worst_unsound[kind],
            "ratio_median": float(np.nanmedian(r)), "ratio_p99": float(np.nanpercentile(r, 99)), "ratio_min": float(np.nanmin(r)),
            "conservatism_median": float(np.median(c)), "conservatism_p99": float(np.percentile(c, 99)),
            **box["per_type"][kind],
        }
    return out


def measure_box(
    scenario: Scenario, mode: str, steps: list[tuple[Any, ...]], kinds: list[str], infeasible: list[int], samples: int,
) -> dict[str, Any]:
    """The box ratio of every row of every step and the false-infeasible count against the box (module doc)."""
    loop = scenario.loop
    filt = loop.safety_filter
    oracle = box_oracle_for(scenario, samples=samples)
    lower, upper = oracle.lower, oracle.upper
    truth = oracle.truth
    rigid = oracle.payload is not None

    def box_of(theta_hat: NDArray, theta_ub: float) -> tuple[NDArray, NDArray]:
        if mode == "oracle":
            return truth, truth
        fault = filt.estimate_fault(theta_hat, theta_ub) if hasattr(filt, "estimate_fault") else None
        if mode == "icl" and fault is None:
            centre = filt.parameter_set.project(theta_hat)
            return np.maximum(lower, centre - theta_ub), np.minimum(upper, centre + theta_ub)
        return lower, upper

    ratios: dict[str, list[float]] = {k: [] for k in set(kinds)}
    exact = {k: 0 for k in set(kinds)}
    below = {k: 0 for k in set(kinds)}
    n_models: list[int] = []
    for rows, u, theta_con, _, q, v, _, theta_hat, theta_ub in steps:
        lo, hi = box_of(theta_hat, theta_ub)
        margins, target, thetas, _ = oracle.step_margins(q, v, u, lo, hi)
        n_models.append(len(thetas))
        weight = np.ones(len(thetas)) if rigid else thetas[:, 0]
        values = weight[:, None] * ((target - margins) - rows.target)  # w_k (psi'_k - target), shape (n_models, d)
        worst, true = values.max(axis=0), values[-1]  # (the truth is the last model)
        used = rows.a @ u + theta_con + rows.c
        size = 1e-9 * (1.0 + np.abs(true) + np.abs(used))
        for i, kind in enumerate(kinds):
            below[kind] += int(used[i] < worst[i] - size[i])
            if worst[i] - true[i] <= size[i]:
                exact[kind] += 1
            else:
                ratios[kind].append(float((used[i] - true[i]) / (worst[i] - true[i])))
    false = 0
    for k in infeasible:
        _, u, _, _, q, v, _, theta_hat, theta_ub = steps[k]
        false += int(oracle.check(q, v, *box_of(theta_hat, theta_ub), start=u).feasible)
    per_type = {}
    for kind in sorted(set(kinds)):
        r = np.array(ratios[kind]) if ratios[kind] else np.array([np.nan])
        per_type[kind] = {
            "box_ratio_median": float(np.nanmedian(r)), "box_ratio_p99": float(np.nanpercentile(r, 99)),
            "box_exact": exact[kind], "below_box": below[kind],
        }
    return {"false": false, "checked": len(infeasible), "models": int(np.median(n_models)) if n_models else 0, "per_type": per_type}


class _Calls:
    """The filter with its call replaced (spying on every step); everything else passes through."""

    def __init__(self, filt: Any, call: Any) -> None:
        self._filt, self._call = filt, call

    def __call__(self, *args: Any) -> Any:
        return self._call(*args)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._filt, name)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--json", metavar="PATH", help="write every number here")
    parser.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run (default 10)")
    parser.add_argument("--modes", nargs="+", default=["oracle", "icl", "robust"])
    parser.add_argument("--models", nargs="+", default=list(MODELS))
    parser.add_argument("--check", type=int, default=None, metavar="N",
                        help="infeasible steps checked by the oracle and the box oracle per run (default 200; 30 with --quick)")
    parser.add_argument("--samples", type=int, default=4, metavar="N", help="random points inside the box besides its vertices (default 4)")
    parser.add_argument("--quick", action="store_true", help="1 s per run (a smoke test)")
    args = parser.parse_args()
    duration = 1.0 if args.quick else args.duration
    check = args.check if args.check is not None else (30 if args.quick else 200)
    results = []
    print(f"iclsafe at {Path(iclsafe.__file__).parent} ({'rows built at an input' if NEW_ROWS else 'trust-region rows'}), {duration:g} s per run")
    print(f"{'model':15s} {'mode':7s} {'type':12s} {'rows':>7s} {'exact':>7s} {'ratio med':>10s} {'ratio p99':>10s} {'min':>7s} "
          f"{'cons. med':>10s} {'cons. p99':>10s} {'unsound':>7s} {'box med':>8s} {'box p99':>8s} {'box-ex':>7s} {'<box':>6s}  "
          "infeasible (false/checked) [box false/checked, models]  h>0")
    for name in args.models:
        for mode in args.modes:
            r = measure(name, mode, duration, check, args.samples)
            results.append(r)
            for kind, t in r["per_type"].items():
                print(f"{name:15s} {mode:7s} {kind:12s} {t['rows']:7d} {t['exact']:7d} {t['ratio_median']:10.3g} {t['ratio_p99']:10.3g} "
                      f"{t['ratio_min']:7.3g} {t['conservatism_median']:10.3g} {t['conservatism_p99']:10.3g} {t['unsound']:7d} "
                      f"{t['box_ratio_median']:8.3g} {t['box_ratio_p99']:8.3g} {t['box_exact']:7d} {t['below_box']:6d}  "
                      f"{r['infeasible_steps']:6d} ({r['false_infeasible']}/{r['infeasible_checked']}) "
                      f"[{r['box_false_infeasible']}/{r['box_checked']}, {r['box_models']}]  {r['barrier_violation_steps']}"
                      + ("" if r["status"] == "completed" else f"  [{r['status']} at {r['steps']} steps]"))
            sys.stdout.flush()
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps({"new_rows": NEW_ROWS, "duration": duration, "runs": results}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
