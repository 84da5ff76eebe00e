"""Every physics step to a Rerun ``.rrd`` file, sent in column chunks.

Logging one step at a time costs ~50 us (ten physics steps); the recorder instead
takes row ranges of the preallocated :class:`~iclsafe.simulation.Trace` and sends
each entity as one column with ``send_columns``. Timelines: ``step`` (sequence) and
``sim_time`` (duration, seconds).

Entities (``d`` barriers, ``m`` inputs, ``p`` parameters):

=============================  =============================================
``/world/safe_set/<barrier>``  zero level of each barrier, masked by the others (static)
``/world/barrier_surfaces/..`` half-planes and disks extruded out of the drawing plane (static)
``/world/model/<body>/<geom>`` the MJCF's geoms; ``/world/model/<body>`` their pose per step
``/world/reference_path``      the reference over the run (static)
``/world/position``            the barrier coordinates at each step (the trail)
``/world/reference``           position reference at each step
``/barriers/h``                ``h_i``, ``(d,)`` per step; ``/barriers/max_h`` their max
``/barriers/psi``              ``psi_i`` (the function each row keeps <= 0)
``/control/u_nom``, ``/control/u``  nominal and applied input, ``(m,)``
``/estimate/theta/<name>``     ``[theta_hat, theta_true]``
``/estimate/bound``            ``[||theta_tilde||, theta_UB]``; ``/estimate/log10_bound`` the same in log10
``/estimate/lambda_min``       ``lambda_min(S)``
``/filter/active``, ``/filter/infeasible``  0/1 per step
``/filter/slack``, ``/filter/theta_con``    per barrier row
``/filter/solve_time_us``      QP wall time [us] (a step run in a compiled chunk: the chunk's time per step)
``/loop/fault``                0/1 per step: a fault was detected (filter fault or refused ICL data)
``/estimate/certificate_reset`` 0/1 per step: the self-check found the certificate false and restarted it
``/estimate/log10_bound/reset`` a marker on the bound plot at each reset (only those steps)
``/events/certificate_reset``  a text event at each reset
``/state/q``, ``/state/v``     configuration and velocity
=============================  =============================================

The file is written as ``.<name>.partial`` next to the target and moved into place by
:meth:`RerunRecorder.close`, so an existing recording is only replaced by a finished one;
:meth:`RerunRecorder.abort` (a run that failed before its first step) deletes the partial
file and leaves the target untouched.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import os
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
from numpy.typing import NDArray

from ..barriers import BarrierSet
from ..barriers.dispatch import values_at
from ..barriers.surface import Circle, Segment
from ..simulation.summary import check_output_path
from ..simulation.trace import Trace
from ..files import partial_path
from .blueprint import default_blueprint
from .drawing import Drawing
from .mujoco_geometry import MujocoGeometry


def _heap_trimmer():  # type: ignore[no-untyped-def]
    """glibc's ``malloc_trim``, or ``None`` elsewhere."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        trim = libc.malloc_trim
    except (OSError, AttributeError):
        return None
    trim.argtypes = [ctypes.c_size_t]
    trim.restype = ctypes.c_int
    return trim


_MALLOC_TRIM = _heap_trimmer()

FLUSH_POLL_SECONDS = 1.0
"""How long one wait for the file writer lasts before the recorder looks whether it can still make progress."""

FLUSH_STALL_SECONDS = 60.0
"""A flush whose file has not grown for this long, with room on the disk, is given up (the writer is stuck)."""

FULL_DISK_BYTES = 64 * 1024
"""Free bytes under which a flush that is not done counts as stopped by a full disk."""


def _timed_out(err: BaseException) -> bool:
    return isinstance(err, RuntimeError) and "timed out" in str(err).lower()


def flush_stream(stream: Any, partial: Path) -> None:
    """``stream.flush()`` that cannot hang: rerun's flush may wait forever once its file writer stopped (a full disk
    at the wrong moment); this waits while the file grows, and raises once it cannot.

    Raises:
        OSError: ``ENOSPC`` (the disk under ``partial`` is full), ``ENOENT`` (the file or its folder vanished), or
            ``EIO`` (no progress for ``FLUSH_STALL_SECONDS``); or the writer's own error.
    """
    size, since = -1, time.monotonic()
    while True:
        try:
            stream.flush(timeout_sec=FLUSH_POLL_SECONDS)
            return
        except RuntimeError as err:
            if not _timed_out(err):
                raise
        try:
            now = os.stat(partial).st_size
            free = shutil.disk_usage(partial.parent).free
        except FileNotFoundError:
            raise FileNotFoundError(errno.ENOENT, "the recording's unfinished file or its folder vanished", str(partial)) from None
        if free < FULL_DISK_BYTES:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(partial))
        if now != size:
            size, since = now, time.monotonic()
        elif time.monotonic() - since > FLUSH_STALL_SECONDS:
            raise OSError(errno.EIO, f"the recording's writer made no progress for {FLUSH_STALL_SECONDS:g} s", str(partial))


def abandon(stream: Any) -> None:
    """Give up on ``stream`` after a flush that could not finish (:func:`flush_stream` raised): never touch it again.

    When rerun's file writer stops on a full disk at the wrong moment, the stream's own thread waits for it forever,
    and so does every later call that waits for that thread: ``disconnect``, and the flush of every stream that rerun
    runs at exit (``rerun_shutdown``, which an interpreter then never finishes; seen as a command that printed its
    one-line error and did not exit). So the stream is not disconnected, and rerun's at-exit flush is switched off
    for this process (``rr.unregister_shutdown``, a no-op the second time): another rerun stream of the process is
    then not flushed at exit unless its owner does it (``flush`` or ``disconnect``). A stream freed at the
    interpreter's teardown waits for its thread as well, so one reference to it is never released."""
    rr.unregister_shutdown()
    ctypes.pythonapi.Py_IncRef(ctypes.py_object(stream))


_BOUNDARY_COLOR = (255, 140, 0)
_PATH_COLOR = (60, 170, 60)
_POSITION_COLOR = (40, 90, 220)
_SURFACE_COLOR = (255, 140, 0, 70)


def safe_set_outline(bset: BarrierSet, lower: NDArray[np.float64], upper: NDArray[np.float64]) -> dict[str, list[NDArray[np.float64]]]:
    """Per barrier, the parts of its zero level that bound the set (where the others are <= 0)."""
    out: dict[str, list[NDArray[np.float64]]] = {}
    for barrier in bset.barriers:
        runs: list[NDArray[np.float64]] = []
        for line in barrier.boundary(lower, upper):
            others = [values_at(b, line) for b in bset.barriers if b is not barrier]
            keep = np.all(np.array(others) <= 1e-9, axis=0) if others else np.ones(len(line), bool)
            edges = np.flatnonzero(np.diff(np.concatenate([[0], keep.astype(int), [0]])))
            runs.extend(line[a:b] for a, b in zip(edges[::2], edges[1::2]) if b - a >= 2)
        out[barrier.name] = runs
    return out


def _rotation_quaternion(columns: NDArray[np.float64]) -> rr.Quaternion:
    """Rerun quaternion of the rotation whose matrix has these columns."""
    import mujoco

    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(columns).reshape(9))
    return rr.Quaternion(xyzw=[quat[1], quat[2], quat[3], quat[0]])


def barrier_surfaces(bset: BarrierSet, drawing: Drawing, depth: float) -> dict[str, Any]:
    """Each barrier's :meth:`~iclsafe.barriers.Barrier.surfaces` extruded ``+-depth`` out of the drawing plane:
    segments as thin boxes, circles as cylinders."""
    out: dict[str, Any] = {}
    a0, a1 = ("xyz".index(a) for a in drawing.plane)
    normal_axis = np.zeros(3)
    normal_axis[3 - a0 - a1] = 1.0
    for barrier in bset.barriers:
        for surface in barrier.surfaces(drawing.lower, drawing.upper):
            if isinstance(surface, Segment):
                ends = drawing.embed(np.array([surface.start, surface.end]))
                tangent = ends[1] - ends[0]
                length = float(np.linalg.norm(tangent))
                t = tangent / length
                n = np.cross(normal_axis, t)
                frame = np.column_stack([t, n, normal_axis])
                if np.linalg.det(frame) < 0:
                    frame[:, 1] *= -1
                out[barrier.name] = rr.Boxes3D(
                    half_sizes=[[length / 2, 1e-3, depth]], centers=[ends.mean(axis=0)],
                    quaternions=[_rotation_quaternion(frame)], colors=[_SURFACE_COLOR], fill_mode=rr.components.FillMode.Solid,
                )
            elif isinstance(surface, Circle):
                center = drawing.embed(np.asarray(surface.center)[None])[0]
                z = normal_axis
                x = drawing.embed(np.array([[1.0, 0.0]]))[0]
                frame = np.column_stack([x, np.cross(z, x), z])
                out[barrier.name] = rr.Cylinders3D(
                    lengths=[2 * depth], radii=[surface.radius], centers=[center],
                    quaternions=[_rotation_quaternion(frame)], colors=[_SURFACE_COLOR], fill_mode=rr.components.FillMode.Solid,
                )
    return out


class RerunRecorder:
    """Writes trace rows to an ``.rrd`` file as they are produced.

    Args:
        path: Output file (its directory must exist).
        names: ``Trace.names`` (barriers, theta, inputs, q).
        theta_true: True parameters, to plot the estimate against (evaluation only).
        title: Shown in the viewer.
        drawing: How the barrier coordinates map into the 3-D world view (``None``: x-y plane).
        planar_set: The barrier set drawn in the world view (outline and surfaces).
        geometry: The MJCF model to draw and move, if any.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        names: dict[str, tuple[str, ...]],
        theta_true: NDArray[np.float64],
        title: str = "iclsafe",
        drawing: Drawing | None = None,
        planar_set: BarrierSet | None = None,
        geometry: MujocoGeometry | None = None,
    ) -> None:
        path = check_output_path(path, "recording")
        self.path = path
        # Write next to the target and move it into place on close, so an existing
        # recording is only replaced by a finished (or, after an error, flushed) one.
        self._partial = partial_path(path)
        self.names = names
        self.theta_true = np.asarray(theta_true, dtype=float)
        self.drawing = drawing or Drawing(lower=np.array([-1.0, -1.0]), upper=np.array([1.0, 1.0]))
        self.geometry = geometry
        self._stream = rr.RecordingStream(application_id="iclsafe", recording_id=None)
        self._stream.save(str(self._partial), default_blueprint=default_blueprint(title, self.drawing))
        self._stream.send_recording_name(title)
        self._closed = False
        self._abandoned = False
        self._static(planar_set)

    FIXED_BYTES = 256 * 1024
    """What a recording holds whatever its length, an upper estimate: the header, the blueprint and the static
    entities (~200 kB measured on the point mass and the Panda). A disk with less room than this plus the steps
    is refused up front: rerun's ``save`` can wait forever when the disk fills while it writes them."""

    @staticmethod
    def bytes_per_step(*, d: int, m: int, p: int, nq: int, nv: int, n_reference: int, moving_bodies: int = 0, stride: int = 10) -> int:
        """Estimated file size per recorded step [bytes] (an upper estimate; 600-700 measured on the point mass).

        Every entity costs its two index columns (``step``, ``sim_time``: 16 bytes) and 8 bytes
        per scalar per row; poses of moving bodies (7 numbers) every ``stride`` steps.
        """
        entities = 19 + p + (1 if n_reference == 2 else 0) + (1 if nv else 0)
        scalars = 3 + 3 * (n_reference == 2) + 4 * d + 1 + 2 * m + 2 * p + 4 + 4 + 1 + nq + nv
        return 16 * entities + 8 * scalars + (moving_bodies * (16 + 8 * 7)) // max(stride, 1)

    # ---------------------------------------------------------------- static
    def _static(self, planar_set: BarrierSet | None) -> None:
        s, drawing = self._stream, self.drawing
        s.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        if planar_set is not None:
            for name, runs in safe_set_outline(planar_set, drawing.lower, drawing.upper).items():
                if runs:
                    strips = [drawing.embed(r) for r in runs]
                    s.log(f"/world/safe_set/{name}", rr.LineStrips3D(strips, colors=_BOUNDARY_COLOR, radii=0.004), static=True)
            if drawing.surface_depth > 0:
                for name, archetype in barrier_surfaces(planar_set, drawing, drawing.surface_depth).items():
                    s.log(f"/world/barrier_surfaces/{name}", archetype, static=True)
        if drawing.reference_path is not None:
            s.log(
                "/world/reference_path",
                rr.LineStrips3D([drawing.embed(drawing.reference_path)], colors=_PATH_COLOR, radii=0.002),
                static=True,
            )
        if self.geometry is not None:
            self.geometry.log_static(s)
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
        s.log(
            "/estimate/log10_bound/reset",
            rr.SeriesPoints(names=["certificate reset"], markers=["cross"], marker_sizes=[8.0], colors=[[220, 40, 40]]),
            static=True,
        )
        s.log("/filter/slack", rr.SeriesLines(names=[f"slack[{n}]" for n in b]), static=True)
        s.log("/filter/theta_con", rr.SeriesLines(names=[f"theta_con[{n}]" for n in b]), static=True)

    # ----------------------------------------------------------------- rows
    def write(self, trace: Trace, start: int, stop: int) -> None:
        """Send rows ``[start, stop)`` of ``trace``, one column per entity.

        (Sending from a worker thread was measured slower: the GIL contention with the
        control loop costs more than the conversions it would overlap.)
        """
        if stop <= start:
            return
        s = self._stream
        sl = slice(start, stop)
        n = stop - start
        first = trace.first_step
        idx = [
            rr.TimeColumn("step", sequence=np.arange(first + start, first + stop)),
            rr.TimeColumn("sim_time", duration=trace.time[sl]),
        ]

        def scalars(entity: str, values: Any) -> None:
            s.send_columns(entity, indexes=idx, columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)))

        embed = self.drawing.embed
        s.send_columns("/world/position", indexes=idx, columns=rr.Points3D.columns(positions=embed(trace.points[sl, self.drawing.points_slice])))
        if trace.reference.shape[1] == 2:
            s.send_columns("/world/reference", indexes=idx, columns=rr.Points3D.columns(positions=embed(trace.reference[sl])))
        if self.geometry is not None:
            self._send_poses(trace, start, stop)
        scalars("/barriers/h", trace.h[sl])
        scalars("/barriers/max_h", trace.h[sl].max(axis=1))
        scalars("/barriers/psi", trace.psi[sl])
        scalars("/control/u_nom", trace.u_nom[sl])
        scalars("/control/u", trace.u[sl])
        theta_hat = trace.theta_hat[sl]
        truth = trace.theta_true[sl] if trace.theta_true.shape[0] else np.full_like(theta_hat, np.nan)
        truth = np.where(np.isnan(truth), self.theta_true, truth)  # the truth of each step (it may change)
        for j, name in enumerate(self.names["theta"]):
            scalars(f"/estimate/theta/{name}", np.column_stack([theta_hat[:, j], truth[:, j]]))
        error = np.linalg.norm(theta_hat - truth, axis=1)
        bound = np.column_stack([error, trace.theta_ub[sl]])
        scalars("/estimate/bound", bound)
        log_bound = np.log10(np.maximum(bound, 1e-300))
        scalars("/estimate/log10_bound", log_bound)
        resets = np.flatnonzero(trace.reset[sl]) if trace.reset.shape[0] else np.zeros(0, dtype=int)
        scalars("/estimate/certificate_reset", trace.reset[sl].astype(float) if trace.reset.shape[0] else np.zeros(n))
        if resets.size:  # sparse: a marker on the bound plot and an event, only on those steps
            at = [
                rr.TimeColumn("step", sequence=first + start + resets),
                rr.TimeColumn("sim_time", duration=trace.time[sl][resets]),
            ]
            s.send_columns("/estimate/log10_bound/reset", indexes=at, columns=rr.Scalars.columns(scalars=log_bound[resets, 1]))
            texts = [
                f"self-check: certificate found false at t={trace.time[sl][i]:.4f} s; estimator restarted, "
                "robust bound from the next step"
                for i in resets
            ]
            s.send_columns("/events/certificate_reset", indexes=at, columns=rr.TextLog.columns(text=texts))
        scalars("/estimate/lambda_min", trace.lambda_min[sl])
        scalars("/filter/active", trace.active[sl].astype(float))
        scalars("/filter/infeasible", trace.infeasible[sl].astype(float))
        scalars("/filter/slack", trace.slack[sl])
        scalars("/filter/theta_con", trace.theta_con[sl])
        scalars("/filter/solve_time_us", trace.solve_time[sl] * 1e6)
        scalars("/loop/fault", trace.fault[sl].astype(float))
        scalars("/state/q", trace.q[sl])
        if trace.v.shape[1]:
            scalars("/state/v", trace.v[sl])
        if _MALLOC_TRIM is not None:
            # The columns are encoded and written by Rerun's threads; the heap they leave
            # behind fragments, and the peak RSS of a long recorded run kept creeping up
            # without this (one call per chunk, about a millisecond).
            _MALLOC_TRIM(0)

    def _send_poses(self, trace: Trace, start: int, stop: int) -> None:
        """The moving bodies' poses at the global steps of rows ``[start, stop)`` that lie on the stride grid."""
        g = self.geometry
        assert g is not None
        if not g.moving_bodies:
            return
        first = trace.first_step
        lo = -(-(first + start) // g.stride) * g.stride
        steps = np.arange(lo, first + stop, g.stride)
        if steps.size == 0:
            return
        rows = steps - first
        indexes = [rr.TimeColumn("step", sequence=steps), rr.TimeColumn("sim_time", duration=trace.time[rows])]
        pos, quat = g.body_poses(trace.q[rows])
        xyzw = quat[:, :, [1, 2, 3, 0]]
        for j, body in enumerate(g.moving_bodies):
            self._stream.send_columns(
                g.body_paths[body], indexes=indexes,
                columns=rr.Transform3D.columns(translation=pos[:, j], quaternion=xyzw[:, j]),
            )

    def _flush(self) -> None:
        """:func:`flush_stream`; a flush that fails gives the stream up (:func:`abandon`) before the error goes on."""
        try:
            flush_stream(self._stream, self._partial)
        except Exception:  # (an interrupt is not a stuck writer: abort may still flush)
            self._abandoned = True
            abandon(self._stream)
            raise

    def close(self) -> None:
        """Flush and close the file, then move it to its path (idempotent)."""
        if not self._closed:
            self._flush()
            self._stream.disconnect()
            self._closed = True
            os.replace(self._partial, self.path)

    def abort(self) -> None:
        """Close and delete the partial file without touching the target path (idempotent). A stream whose flush
        failed already is not flushed again (:func:`abandon`)."""
        if not self._closed:
            try:
                if not self._abandoned:
                    self._flush()
                    self._stream.disconnect()
            finally:
                self._closed = True
                Path(self._partial).unlink(missing_ok=True)
