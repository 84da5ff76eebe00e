"""A runnable scenario: one closed loop plus what is needed to report and draw it."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..filter import Mode
from ..simulation import ClosedLoop, RunSummary, Trace

MODELS_DIR = Path(__file__).resolve().parents[2] / "models"


def model_label(model: object) -> str:
    """How a scenario reports its model: the path, or the compiled model's name."""
    import mujoco

    return "<compiled MjModel>" if isinstance(model, mujoco.MjModel) else str(model)


@dataclass
class Drawing:
    """How to draw a scenario in the recording's 2-D view.

    Attributes:
        lower, upper: Corners of the arena in the planar coordinates, shape ``(2,)``.
        points_slice: Which entries of ``Trace.points`` are the planar position.
        reference_path: Positions of the reference over the run, shape ``(n, 2)``.
        axis_names: Labels of the two planar axes.
        plane: The world axes the planar coordinates lie in (``"xy"`` or ``"xz"``), for the 3-D view.
        surface_depth: Half-depth [m] of the barrier surfaces drawn out of the plane (0: outlines only).
    """

    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    points_slice: slice = field(default_factory=lambda: slice(0, 2))
    reference_path: NDArray[np.float64] | None = None
    axis_names: tuple[str, str] = ("x", "y")
    plane: str = "xy"
    surface_depth: float = 0.0

    def embed(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Planar points ``(n, 2)`` as world points ``(n, 3)`` in :attr:`plane`."""
        out = np.zeros((len(points), 3))
        out[:, ["xyz".index(a) for a in self.plane]] = points[:, :2]
        return out


@dataclass
class RunResult:
    """A finished run: its summary and its full trace."""

    summary: RunSummary
    trace: Trace


@dataclass
class Scenario:
    """Everything to run one scenario in one mode.

    Attributes:
        name: Scenario name (goes into the summary).
        mode: The filter's mode.
        loop: The closed loop, ready to run.
        theta_true: True parameters (evaluation only).
        drawing: 2-D drawing information for the recording.
        parameters: The gains and settings used, for reports.
    """

    name: str
    mode: Mode
    loop: ClosedLoop
    theta_true: NDArray[np.float64]
    drawing: Drawing
    parameters: dict[str, Any] = field(default_factory=dict)

    def run(self, duration: float, *, rrd: str | Path | None = None) -> RunResult:
        """Run for ``duration`` seconds, recording every step to ``rrd`` if given.

        Bad settings and an unsafe initial state are reported before any file is opened.
        """
        from ..estimator import steps_in

        steps_in(duration, self.loop.dynamics.dt, "duration")
        self.loop.check_initial_state()
        sink = None
        if rrd is not None:
            from ..recording import RerunRecorder

            sink = RerunRecorder.for_scenario(self, rrd)
        trace, wall = self.loop.run(duration, sink=sink)
        est = self.loop.estimator
        summary = RunSummary.from_trace(
            trace,
            scenario=self.name,
            mode=self.mode.value,
            dt=self.loop.dynamics.dt,
            theta_names=tuple(self.loop.dynamics.theta_names),
            theta_true=self.theta_true,
            theta_hat_final=est.theta_hat,
            theta_ub_final=est.theta_ub,
            wall_time_s=wall,
            recording=None if rrd is None else str(rrd),
        )
        return RunResult(summary, trace)
