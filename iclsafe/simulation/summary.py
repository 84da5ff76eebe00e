"""The run summary every demo prints and writes as JSON."""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .trace import Trace

SERIES_DT = 0.1  # [s] bin width of max_barrier_series


@dataclass
class RunSummary:
    """One run, reduced to the numbers that say whether it was safe and how well it learned.

    Attributes:
        scenario, mode: What ran.
        physics_dt: Step [s]; duration [s]; steps.
        theta_names, theta_true, theta_hat_initial, theta_hat_final: Parameters.
        theta_error_initial, theta_error_final: ``||theta_true - theta_hat||`` at the start and end.
        theta_bound_final: ``theta_UB`` at the end.
        max_barrier: Max over all steps and barriers of ``h_i(x)`` (position level, the
            paper's ``B``); ``<= 0`` means the run stayed in the safe set.
        max_barrier_series: ``{"dt": 0.1, "values": [...]}``, the max of ``h`` over each bin.
        barrier_violation_steps: Steps with any ``h_i > 0``.
        bound_violation_steps: Steps with ``||theta_tilde|| > theta_UB`` (the certificate failed).
        infeasible_steps: Steps where the QP had no solution (the relaxed QP was used).
        filter_active_fraction: Fraction of steps where the filter changed the nominal input.
        wall_time_s, us_per_step: Wall time of the loop.
        recording: Path of the ``.rrd`` file, or ``None``.
    """

    scenario: str
    mode: str
    physics_dt: float
    duration: float
    steps: int
    theta_names: list[str]
    theta_true: list[float]
    theta_hat_initial: list[float]
    theta_hat_final: list[float]
    theta_error_initial: float
    theta_error_final: float
    theta_bound_final: float
    max_barrier: float
    max_barrier_series: dict[str, Any]
    barrier_violation_steps: int
    bound_violation_steps: int
    infeasible_steps: int
    filter_active_fraction: float
    wall_time_s: float
    us_per_step: float
    recording: str | None

    @classmethod
    def from_trace(
        cls,
        trace: Trace,
        *,
        scenario: str,
        mode: str,
        dt: float,
        theta_names: tuple[str, ...],
        theta_true: NDArray[np.float64],
        theta_hat_final: NDArray[np.float64],
        theta_ub_final: float,
        wall_time_s: float,
        recording: str | None,
    ) -> "RunSummary":
        n = trace.steps
        hmax = trace.max_barrier()
        error = trace.theta_error(theta_true)
        per_bin = max(int(round(SERIES_DT / dt)), 1)
        bins = [float(hmax[i : i + per_bin].max()) for i in range(0, n, per_bin)]
        theta_true = np.asarray(theta_true, dtype=float)
        return cls(
            scenario=scenario,
            mode=mode,
            physics_dt=float(dt),
            duration=float(n * dt),
            steps=int(n),
            theta_names=list(theta_names),
            theta_true=theta_true.tolist(),
            theta_hat_initial=trace.theta_hat[0].tolist() if n else [],
            theta_hat_final=np.asarray(theta_hat_final).tolist(),
            theta_error_initial=float(error[0]) if n else float("nan"),
            theta_error_final=float(np.linalg.norm(theta_true - theta_hat_final)),
            theta_bound_final=float(theta_ub_final),
            max_barrier=float(hmax.max()) if n else float("nan"),
            max_barrier_series={"dt": SERIES_DT, "values": bins},
            barrier_violation_steps=int(np.count_nonzero(hmax > 0.0)),
            bound_violation_steps=int(np.count_nonzero(error > trace.theta_ub[:n])),
            infeasible_steps=int(np.count_nonzero(trace.infeasible[:n])),
            filter_active_fraction=float(np.mean(trace.active[:n])) if n else 0.0,
            wall_time_s=float(wall_time_s),
            us_per_step=float(wall_time_s / n * 1e6) if n else float("nan"),
            recording=recording,
        )

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    def late_peak(self, fraction: float = 1.0 / 3.0) -> float:
        """``L``: max of ``max_barrier_series`` over the last ``fraction`` of the run."""
        values = self.max_barrier_series["values"]
        start = int(len(values) * (1.0 - fraction))
        return float(max(values[start:]))

    def peak_between(self, t0: float, t1: float = float("inf")) -> float:
        """Max of ``max_barrier_series`` over the bins that start in ``[t0, t1)``."""
        dt = self.max_barrier_series["dt"]
        values = self.max_barrier_series["values"]
        picked = [v for i, v in enumerate(values) if t0 <= i * dt + 1e-12 and i * dt < t1 - 1e-12]
        return float(max(picked))


def write_json(data: Any, path: str | Path) -> None:
    """Write ``data`` as JSON atomically: an existing file is replaced only by a complete new one."""
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=directory)
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(data, f, indent=2)
            f.write("\n")
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
