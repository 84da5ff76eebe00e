"""An MJCF model's geoms in Rerun's 3-D view, moved by the recorded configurations.

Generic for any model: every geom of a supported type is logged once, in its body's
frame, under ``/world/model/<body>/<geom>``; each moving body gets a ``Transform3D``
per physics step, computed from the recorded ``q`` by forward kinematics (outside the
control loop, when a chunk is written; one compiled call per chunk, :func:`_poses`).

Supported geom types: sphere, capsule, ellipsoid, cylinder, box, plane (others, e.g.
meshes and height fields, are skipped and listed in :attr:`MujocoGeometry.skipped`).
Body poses are computed from ``q`` with ``mj_kinematics``, so only the kinematics of the
model are used (the same for the truth and the nominal copy).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
import rerun as rr
from numpy.typing import NDArray

from .. import mujoco_calls
from .._jit import jit

_G = mujoco.mjtGeom
_SOLID = rr.components.FillMode.Solid
_PLANE_DEFAULT = 2.0  # [m] half-size drawn for an infinite plane


@jit
def _poses(model, data, qpos, xpos, xquat, q, bodies, pos, quat):  # type: ignore[no-untyped-def]
    """For each row ``k`` of ``q`` ``(n, nq)``: ``qpos = q[k]``, ``mj_kinematics``, then the ``bodies``' rows of
    ``xpos`` and ``xquat`` into ``pos[k]`` ``(b, 3)`` and ``quat[k]`` ``(b, 4)`` (``model``, ``data``: handles,
    :func:`~iclsafe.mujoco_calls.handle`; ``qpos``, ``xpos``, ``xquat``: that data's arrays)."""
    for k in range(q.shape[0]):
        qpos[:] = q[k]
        mujoco_calls.kinematics(model, data)
        for j in range(bodies.size):
            pos[k, j] = xpos[bodies[j]]
            quat[k, j] = xquat[bodies[j]]


def _xyzw(quat_wxyz: NDArray[np.float64]) -> rr.Quaternion:
    w, x, y, z = (float(v) for v in quat_wxyz)
    return rr.Quaternion(xyzw=[x, y, z, w])


def _rgba(rgba: NDArray[np.float32]) -> list[int]:
    return [int(round(255 * float(np.clip(c, 0.0, 1.0)))) for c in rgba]


def _name(model: mujoco.MjModel, obj: mujoco.mjtObj, i: int, prefix: str) -> str:
    return rr.escape_entity_path_part(mujoco.mj_id2name(model, obj, i) or f"{prefix}_{i}")


@dataclass(frozen=True)
class GeomPrimitive:
    """One geom as a Rerun primitive, posed in its body's frame.

    Attributes:
        path: Entity path.
        kind: ``"sphere"``, ``"ellipsoid"``, ``"capsule"``, ``"cylinder"``, ``"box"`` or ``"plane"``.
        translation: Shape ``(3,)``: the centre, or for a capsule its start (Rerun capsules
            run from the origin along local +z).
        quaternion: ``wxyz``, shape ``(4,)``.
        half_sizes: Shape ``(3,)`` (spheres, ellipsoids, boxes, planes).
        radius, length: Capsules and cylinders.
        color: RGBA, 0-255.
    """

    path: str
    kind: str
    translation: NDArray[np.float64]
    quaternion: NDArray[np.float64]
    half_sizes: NDArray[np.float64]
    radius: float
    length: float
    color: list[int]

    def archetype(self):  # type: ignore[no-untyped-def]
        q, c = _xyzw(self.quaternion), [self.color]
        t = [self.translation]
        if self.kind in ("sphere", "ellipsoid"):
            return rr.Ellipsoids3D(half_sizes=[self.half_sizes], centers=t, quaternions=[q], colors=c, fill_mode=_SOLID)
        if self.kind == "capsule":
            return rr.Capsules3D(lengths=[self.length], radii=[self.radius], translations=t, quaternions=[q], colors=c)
        if self.kind == "cylinder":
            return rr.Cylinders3D(lengths=[self.length], radii=[self.radius], centers=t, quaternions=[q], colors=c, fill_mode=_SOLID)
        return rr.Boxes3D(half_sizes=[self.half_sizes], centers=t, quaternions=[q], colors=c, fill_mode=_SOLID)


def geom_primitive(model: mujoco.MjModel, g: int, path: str) -> GeomPrimitive | None:
    """The Rerun primitive of geom ``g`` in its body's frame, or ``None`` for unsupported types."""
    kind = int(model.geom_type[g])
    size = model.geom_size[g]
    pos = model.geom_pos[g].astype(float).copy()
    quat = model.geom_quat[g].astype(float).copy()
    color = _rgba(model.geom_rgba[g])
    zero = np.zeros(3)
    if kind == int(_G.mjGEOM_SPHERE):
        return GeomPrimitive(path, "sphere", pos, quat, np.full(3, size[0]), 0.0, 0.0, color)
    if kind == int(_G.mjGEOM_ELLIPSOID):
        return GeomPrimitive(path, "ellipsoid", pos, quat, size[:3].astype(float), 0.0, 0.0, color)
    if kind == int(_G.mjGEOM_CAPSULE):
        rot = np.zeros(9)
        mujoco.mju_quat2Mat(rot, quat)
        start = pos - rot.reshape(3, 3)[:, 2] * size[1]
        return GeomPrimitive(path, "capsule", start, quat, zero, float(size[0]), float(2 * size[1]), color)
    if kind == int(_G.mjGEOM_CYLINDER):
        return GeomPrimitive(path, "cylinder", pos, quat, zero, float(size[0]), float(2 * size[1]), color)
    if kind == int(_G.mjGEOM_BOX):
        return GeomPrimitive(path, "box", pos, quat, size[:3].astype(float), 0.0, 0.0, color)
    if kind == int(_G.mjGEOM_PLANE):
        hx = size[0] if size[0] > 0 else _PLANE_DEFAULT
        hy = size[1] if size[1] > 0 else _PLANE_DEFAULT
        return GeomPrimitive(path, "plane", pos, quat, np.array([hx, hy, 1e-3]), 0.0, 0.0, color)
    return None


class MujocoGeometry:
    """Logs a model's geoms (static) and its bodies' poses (per step).

    Args:
        model: The model to draw (kinematics only are used).
        root: Entity path under which the model is drawn.
        stride: Record body poses every ``stride`` physics steps (10: 100 Hz at 1 kHz);
            the data entities keep every step, the 3-D model is animated at this rate.
    """

    def __init__(self, model: mujoco.MjModel, root: str = "/world/model", stride: int = 10) -> None:
        self.model = model
        self.stride = max(int(stride), 1)
        self.data = mujoco.MjData(model)
        self.root = root
        geom_bodies = {int(b) for b in model.geom_bodyid}
        self.moving_bodies = [b for b in sorted(geom_bodies) if b != 0]
        self.body_paths = {b: f"{root}/{_name(model, mujoco.mjtObj.mjOBJ_BODY, b, 'body')}" for b in geom_bodies}
        self.body_paths[0] = f"{root}/world"
        self.primitives: list[GeomPrimitive] = []
        self.skipped: list[str] = []
        for g in range(model.ngeom):
            path = f"{self.body_paths[int(model.geom_bodyid[g])]}/{_name(model, mujoco.mjtObj.mjOBJ_GEOM, g, 'geom')}"
            primitive = geom_primitive(model, g, path)
            if primitive is None:
                self.skipped.append(path)
            else:
                self.primitives.append(primitive)

    def log_static(self, stream: rr.RecordingStream) -> None:
        """The geoms, each in its body's frame."""
        for primitive in self.primitives:
            stream.log(primitive.path, primitive.archetype(), static=True)

    def body_poses(self, q: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World positions ``(n, b, 3)`` and ``wxyz`` quaternions ``(n, b, 4)`` of the moving bodies at each row of ``q``."""
        m, d = self.model, self.data
        q = np.ascontiguousarray(q, dtype=float).reshape(-1, m.nq)
        bodies = np.array(self.moving_bodies, dtype=np.intp)
        pos = np.empty((q.shape[0], bodies.size, 3))
        quat = np.empty((q.shape[0], bodies.size, 4))
        _poses(mujoco_calls.handle(m), mujoco_calls.handle(d), d.qpos, d.xpos, d.xquat, q, bodies, pos, quat)
        return pos, quat
