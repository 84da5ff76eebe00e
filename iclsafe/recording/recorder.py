"""Every physics step to a Rerun ``.rrd`` file, sent in column chunks.

Logging one step at a time costs ~50 us (ten physics steps); the recorder instead
takes row ranges of the preallocated :class:`~iclsafe.simulation.Trace` and sends
each entity as one column with ``send_columns``. Timelines: ``step`` (sequence) and
``sim_time`` (duration, seconds).

Entities (``d`` barriers, ``m`` inputs, ``p`` parameters):

=============================  =============================================
``/world/safe_set/<barrier>``  zero level of each barrier, masked by the others (static)
``/world/reference_path``      the reference over the run (static)
``/world/position``            planar position at each step (``z = 0``)
``/world/reference``           position reference at each step
``/barriers/h``                ``h_i``, ``(d,)`` per step; ``/barriers/max_h`` their max
``/barriers/psi``              ``psi_i`` (the function each row keeps <= 0)
``/control/u_nom``, ``/control/u``  nominal and applied input, ``(m,)``
``/estimate/theta/<name>``     ``[theta_hat, theta_true]``
``/estimate/bound``            ``[||theta_tilde||, theta_UB]``; ``/estimate/log10_bound`` the same in log10
``/estimate/lambda_min``       ``lambda_min(S)``
``/filter/active``, ``/filter/infeasible``  0/1 per step
``/filter/slack``, ``/filter/theta_con``    per barrier row
``/filter/solve_time_us``      QP wall time [us]
``/state/q``, ``/state/v``     configuration and velocity
=============================  =============================================
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import rerun as rr
from numpy.typing import NDArray

from ..barriers import BarrierSet
from ..exceptions import ConfigurationError
from ..simulation.trace import Trace
from .blueprint import default_blueprint

if TYPE_CHECKING:
    from ..scenarios import Drawing, Scenario

_BOUNDARY_COLOR = (255, 140, 0)
_PATH_COLOR = (60, 170, 60)
_POSITION_COLOR = (40, 90, 220)


def safe_set_outline(bset: BarrierSet, lower: NDArray[np.float64], upper: NDArray[np.float64]) -> dict[str, list[NDArray[np.float64]]]:
    """Per barrier, the parts of its zero level that bound the set (where the others are <= 0)."""
    out: dict[str, list[NDArray[np.float64]]] = {}
    for barrier in bset.barriers:
        runs: list[NDArray[np.float64]] = []
        for line in barrier.boundary(lower, upper):
            others = [b.value(line) for b in bset.barriers if b is not barrier]
            keep = np.all(np.array(others) <= 1e-9, axis=0) if others else np.ones(len(line), bool)
            edges = np.flatnonzero(np.diff(np.concatenate([[0], keep.astype(int), [0]])))
            runs.extend(line[a:b] for a, b in zip(edges[::2], edges[1::2]) if b - a >= 2)
        out[barrier.name] = runs
    return out


class RerunRecorder:
    """Writes trace rows to an ``.rrd`` file as they are produced.

    Args:
        path: Output file (its directory must exist).
        names: ``Trace.names`` (barriers, theta, inputs, q).
        theta_true: True parameters, to plot the estimate against (evaluation only).
        title: Shown in the viewer.
        outline: Static polylines of the safe-set boundary, name -> list of ``(n, 2)``.
        reference_path: Static polyline of the reference, ``(n, 2)``.
        points_slice: Entries of ``Trace.points`` that are the planar position.
        static: Extra callables ``f(recording_stream)`` that log static content.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        names: dict[str, tuple[str, ...]],
        theta_true: NDArray[np.float64],
        title: str = "iclsafe",
        outline: dict[str, list[NDArray[np.float64]]] | None = None,
        reference_path: NDArray[np.float64] | None = None,
        points_slice: slice = slice(0, 2),
        static: Sequence[Callable[[rr.RecordingStream], None]] = (),
    ) -> None:
        path = Path(path)
        if path.is_dir():
            raise ConfigurationError(f"recording path {str(path)!r} is a directory; give a file name such as run.rrd")
        if not path.parent.exists():
            raise ConfigurationError(f"cannot write the recording {str(path)!r}: directory {str(path.parent)!r} does not exist")
        self.path = path
        # Write next to the target and move it into place on close, so an existing
        # recording is only replaced by a finished (or, after an error, flushed) one.
        self._partial = path.with_name(f".{path.name}.partial")
        self.names = names
        self.theta_true = np.asarray(theta_true, dtype=float)
        self.points_slice = points_slice
        self._stream = rr.RecordingStream(application_id="iclsafe", recording_id=None)
        self._stream.save(str(self._partial), default_blueprint=default_blueprint(title))
        self._stream.send_recording_name(title)
        self._closed = False
        self._static(outline or {}, reference_path, static)

    @classmethod
    def for_scenario(cls, scenario: "Scenario", path: str | Path) -> "RerunRecorder":
        """A recorder laid out for ``scenario`` (its safe set outline and reference)."""
        drawing: Drawing = scenario.drawing
        loop = scenario.loop
        outline: dict[str, list[NDArray[np.float64]]] = {}
        offset = 0
        for bset in loop.barrier_sets:
            k = bset.barriers[0].dim
            if k == 2 and offset == drawing.points_slice.start:
                outline.update(safe_set_outline(bset, drawing.lower, drawing.upper))
            offset += k
        names = {
            "barriers": loop.barrier_names,
            "theta": tuple(loop.dynamics.theta_names),
            "inputs": tuple(loop.dynamics.input_names),
            "q": tuple(loop.dynamics.configuration_names()),
        }
        return cls(
            path,
            names=names,
            theta_true=scenario.theta_true,
            title=f"{scenario.name} ({scenario.mode.value})",
            outline=outline,
            reference_path=drawing.reference_path,
            points_slice=drawing.points_slice,
            static=[scenario.extra_static] if scenario.extra_static is not None else [],
        )

    # ---------------------------------------------------------------- static
    def _static(
        self,
        outline: dict[str, list[NDArray[np.float64]]],
        reference_path: NDArray[np.float64] | None,
        static: Sequence[Callable[[rr.RecordingStream], None]],
    ) -> None:
        s = self._stream
        s.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        for name, runs in outline.items():
            if runs:
                strips = [np.column_stack([r, np.zeros(len(r))]) for r in runs]
                s.log(f"/world/safe_set/{name}", rr.LineStrips3D(strips, colors=_BOUNDARY_COLOR, radii=0.006), static=True)
        if reference_path is not None:
            path3 = np.column_stack([reference_path[:, :2], np.zeros(len(reference_path))])
            s.log("/world/reference_path", rr.LineStrips3D([path3], colors=_PATH_COLOR, radii=0.002), static=True)
        b, th, u = self.names["barriers"], self.names["theta"], self.names["inputs"]
        s.log("/barriers/h", rr.SeriesLines(names=[f"h[{n}]" for n in b]), static=True)
        s.log("/barriers/psi", rr.SeriesLines(names=[f"psi[{n}]" for n in b]), static=True)
        s.log("/barriers/max_h", rr.SeriesLines(names=["max_i h_i"]), static=True)
        s.log("/control/u_nom", rr.SeriesLines(names=[f"u_nom[{n}]" for n in u]), static=True)
        s.log("/control/u", rr.SeriesLines(names=[f"u[{n}]" for n in u]), static=True)
        for name in th:
            s.log(f"/estimate/theta/{name}", rr.SeriesLines(names=[f"{name} estimate", f"{name} true"]), static=True)
        for entity in ("/estimate/bound", "/estimate/log10_bound"):
            s.log(entity, rr.SeriesLines(names=["||theta_tilde||", "theta_UB"]), static=True)
        s.log("/filter/slack", rr.SeriesLines(names=[f"slack[{n}]" for n in b]), static=True)
        s.log("/filter/theta_con", rr.SeriesLines(names=[f"theta_con[{n}]" for n in b]), static=True)
        for fn in static:
            fn(s)

    # ----------------------------------------------------------------- rows
    def write(self, trace: Trace, start: int, stop: int) -> None:
        """Send rows ``[start, stop)`` of ``trace``."""
        if stop <= start:
            return
        s = self._stream
        sl = slice(start, stop)
        n = stop - start
        idx = [
            rr.TimeColumn("step", sequence=np.arange(start, stop)),
            rr.TimeColumn("sim_time", duration=trace.time[sl]),
        ]

        def scalars(entity: str, values: Any) -> None:
            s.send_columns(entity, indexes=idx, columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)))

        planar = trace.points[sl, self.points_slice]
        zeros = np.zeros((n, 1))
        s.send_columns("/world/position", indexes=idx, columns=rr.Points3D.columns(positions=np.hstack([planar, zeros])))
        if trace.reference.shape[1] >= 2:
            s.send_columns(
                "/world/reference", indexes=idx,
                columns=rr.Points3D.columns(positions=np.hstack([trace.reference[sl, :2], zeros])),
            )
        scalars("/barriers/h", trace.h[sl])
        scalars("/barriers/max_h", trace.h[sl].max(axis=1))
        scalars("/barriers/psi", trace.psi[sl])
        scalars("/control/u_nom", trace.u_nom[sl])
        scalars("/control/u", trace.u[sl])
        theta_hat = trace.theta_hat[sl]
        for j, name in enumerate(self.names["theta"]):
            scalars(f"/estimate/theta/{name}", np.column_stack([theta_hat[:, j], np.full(n, self.theta_true[j])]))
        error = np.linalg.norm(theta_hat - self.theta_true, axis=1)
        bound = np.column_stack([error, trace.theta_ub[sl]])
        scalars("/estimate/bound", bound)
        with np.errstate(divide="ignore"):
            scalars("/estimate/log10_bound", np.log10(np.maximum(bound, 1e-300)))
        scalars("/estimate/lambda_min", trace.lambda_min[sl])
        scalars("/filter/active", trace.active[sl].astype(float))
        scalars("/filter/infeasible", trace.infeasible[sl].astype(float))
        scalars("/filter/slack", trace.slack[sl])
        scalars("/filter/theta_con", trace.theta_con[sl])
        scalars("/filter/solve_time_us", trace.solve_time[sl] * 1e6)
        scalars("/state/q", trace.q[sl])
        if trace.v.shape[1]:
            scalars("/state/v", trace.v[sl])

    def close(self) -> None:
        """Flush and close the file, then move it to its path (idempotent)."""
        if not self._closed:
            self._stream.flush()
            self._stream.disconnect()
            self._closed = True
            os.replace(self._partial, self.path)
