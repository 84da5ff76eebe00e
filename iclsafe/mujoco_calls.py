"""MuJoCo's C functions called from compiled code, with one source for the compiled and the Python path.

Each function here is a plain Python function over the ``mujoco`` binding, and has a Numba
``overload`` that calls the same C function of ``libmujoco`` by its symbol name. So a kernel that calls
``step(model, data)`` runs MuJoCo's step from compiled code (no Python between physics steps), and
the same kernel under ``NUMBA_DISABLE_JIT=1`` runs it through the binding (the tests compare the
two). The call is by name, not by an address baked into the machine code, so the kernels stay
cacheable on disk (:mod:`iclsafe._jit`): the library shipped inside the ``mujoco`` wheel is loaded
into the process (``llvmlite.binding.load_library_permanently``) when this module is imported,
before any cached kernel is.

**Handles.** Compiled code cannot hold an ``MjModel`` or ``MjData``; it holds their addresses, the
integers :func:`handle` returns (``obj._address``). The Python path maps an address back to its
object (:func:`handle` remembers the object while NUMBA_DISABLE_JIT is set). A handle is valid while its
object lives: the caller keeps the object (a plant, a dynamics form) for as long as it uses the handle.
Array arguments are NumPy arrays (C-contiguous float64); the arrays of an ``MjData`` (``qpos``,
``qvel``, ``ctrl``, ``site_xpos``, ...) are views of its memory, so compiled code reads and writes
them directly between the calls.

**Header fields.** Fields of ``mjData`` that the run needs after a step have no array view:
``time``, ``nefc`` and the warnings' counters. :class:`DataFields` finds them from the views that border them in the
struct (``mjData.energy`` follows ``time``; ``warning`` follows ``solver_fwdinv`` and the
constraint counts follow ``timer``), and checks each offset against the binding on a model of
its own when it is made; where a check fails (another MuJoCo layout) it says so and the caller
keeps to the Python path.

The signatures are MuJoCo 4.2's (``include/mujoco/mujoco.h`` in the wheel): ``mj_step(m, d)``,
``mj_fwdPosition(m, d)``, ``mj_fwdVelocity(m, d)``, ``mj_kinematics(m, d)``, ``mj_comPos(m, d)``,
``mj_fullM(m, d, dst)``, ``mj_jacSite(m, d, jacp, jacr, site)``, ``mj_jacBody(m, d, jacp, jacr, body)``,
``mj_jacDot(m, d, jacp, jacr, point, body)`` (``jacr`` ``NULL`` where only the translational part is asked).
"""

from __future__ import annotations

import ctypes
import os
from pathlib import Path
from typing import Any

import llvmlite.binding as llvm
import mujoco
import numpy as np
from llvmlite import ir
from numba import types
from numba.core import cgutils
from numba.extending import intrinsic, overload
from numpy.typing import NDArray

from ._jit import jit  # noqa: F401  (marks this module a kernel source: the cache guard of _jit watches it)
from .exceptions import ModelError

_DISABLED = os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0")


def _library() -> Path:
    """The ``libmujoco`` shipped inside the ``mujoco`` package."""
    folder = Path(mujoco.__file__).resolve().parent
    found = sorted(folder.glob("libmujoco.so*")) + sorted(folder.glob("libmujoco*.dylib")) + sorted(folder.glob("mujoco*.dll"))
    found = [p for p in found if "filament" not in p.name]
    if not found:
        raise ModelError(f"no libmujoco found in {folder}: the mujoco wheel is expected to ship it")
    return found[0]


LIBRARY = _library()
llvm.load_library_permanently(str(LIBRARY))

_OBJECTS: dict[int, Any] = {}  # the Python path's address -> object (only under NUMBA_DISABLE_JIT)


def handle(obj: mujoco.MjModel | mujoco.MjData) -> int:
    """The address of a model or data, as compiled code passes it (keep ``obj`` alive while you use it)."""
    address = int(obj._address)
    if _DISABLED:
        _OBJECTS[address] = obj
    return address


def _object(address: int) -> Any:
    return _OBJECTS[int(address)]


def _void_call(name: str, n_pointers: int) -> Any:
    """An intrinsic calling the C function ``void name(void*, ..., void*)`` with ``n_pointers`` integer addresses."""

    def typer(typingctx, *args):  # type: ignore[no-untyped-def]
        def codegen(context, builder, signature, llargs):  # type: ignore[no-untyped-def]
            pointer = ir.IntType(8).as_pointer()
            function = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), [pointer] * n_pointers), name)
            builder.call(function, [builder.inttoptr(a, pointer) for a in llargs])
            return context.get_dummy_value()

        return types.void(*([types.intp] * n_pointers)), codegen

    # an intrinsic needs a fixed arity: spell the two used here
    if n_pointers == 2:
        def two(typingctx, a, b):  # type: ignore[no-untyped-def]
            return typer(typingctx, a, b)
        two.__name__ = f"_c_{name}"
        return intrinsic(two)
    if n_pointers == 3:
        def three(typingctx, a, b, c):  # type: ignore[no-untyped-def]
            return typer(typingctx, a, b, c)
        three.__name__ = f"_c_{name}"
        return intrinsic(three)
    raise ValueError(n_pointers)


_c_step = _void_call("mj_step", 2)
_c_kinematics = _void_call("mj_kinematics", 2)
_c_com_pos = _void_call("mj_comPos", 2)
_c_fwd_position = _void_call("mj_fwdPosition", 2)
_c_fwd_velocity = _void_call("mj_fwdVelocity", 2)
_c_full_m = _void_call("mj_fullM", 3)


def _jacobian_call(name: str) -> Any:
    """An intrinsic calling ``void name(const mjModel* m, const mjData* d, mjtNum* jacp, mjtNum* jacr, int id)``
    (``mj_jacSite``, ``mj_jacBody``) with integer addresses and an integer id."""

    def call(typingctx, m, d, jacp, jacr, index):  # type: ignore[no-untyped-def]
        def codegen(context, builder, signature, llargs):  # type: ignore[no-untyped-def]
            pointer = ir.IntType(8).as_pointer()
            fnty = ir.FunctionType(ir.VoidType(), [pointer, pointer, pointer, pointer, ir.IntType(32)])
            function = cgutils.get_or_insert_function(builder.module, fnty, name)
            args = [builder.inttoptr(a, pointer) for a in llargs[:4]] + [builder.trunc(llargs[4], ir.IntType(32))]
            builder.call(function, args)
            return context.get_dummy_value()

        return types.void(types.intp, types.intp, types.intp, types.intp, types.intp), codegen

    call.__name__ = f"_c_{name}"
    return intrinsic(call)


@intrinsic
def _c_jac_dot(typingctx, m, d, jacp, jacr, point, body):  # type: ignore[no-untyped-def]
    """``void mj_jacDot(const mjModel* m, const mjData* d, mjtNum* jacp, mjtNum* jacr, const mjtNum point[3], int body)``."""

    def codegen(context, builder, signature, llargs):  # type: ignore[no-untyped-def]
        pointer = ir.IntType(8).as_pointer()
        fnty = ir.FunctionType(ir.VoidType(), [pointer] * 5 + [ir.IntType(32)])
        function = cgutils.get_or_insert_function(builder.module, fnty, "mj_jacDot")
        args = [builder.inttoptr(a, pointer) for a in llargs[:5]] + [builder.trunc(llargs[5], ir.IntType(32))]
        builder.call(function, args)
        return context.get_dummy_value()

    return types.void(types.intp, types.intp, types.intp, types.intp, types.intp, types.intp), codegen


_c_jac_site = _jacobian_call("mj_jacSite")
_c_jac_body = _jacobian_call("mj_jacBody")


# ------------------------------------------------------------- the functions
def step(model: int, data: int) -> None:
    """``mj_step``: one physics step of ``data`` (handles from :func:`handle`)."""
    mujoco.mj_step(_object(model), _object(data))


def fwd_position(model: int, data: int) -> None:
    """``mj_fwdPosition``: the position-dependent stages (kinematics, inertia, ...)."""
    mujoco.mj_fwdPosition(_object(model), _object(data))


def fwd_velocity(model: int, data: int) -> None:
    """``mj_fwdVelocity``: the velocity-dependent stages (bias and passive forces, ...)."""
    mujoco.mj_fwdVelocity(_object(model), _object(data))


def kinematics(model: int, data: int) -> None:
    """``mj_kinematics``: the positions and orientations of every body, site and joint anchor at ``qpos``."""
    mujoco.mj_kinematics(_object(model), _object(data))


def com_pos(model: int, data: int) -> None:
    """``mj_comPos``: the centres of mass and the motion axes the Jacobians read (after :func:`kinematics`)."""
    mujoco.mj_comPos(_object(model), _object(data))


def full_m(model: int, data: int, out: NDArray[np.float64]) -> None:
    """``mj_fullM``: the dense joint-space inertia ``(nv, nv)`` into ``out`` (C-contiguous float64)."""
    mujoco.mj_fullM(_object(model), _object(data), out)


def jac_site(model: int, data: int, jacp: NDArray[np.float64], site: int) -> None:
    """``mj_jacSite``: the translational Jacobian ``(3, nv)`` of site ``site`` into ``jacp`` (rotation not asked)."""
    mujoco.mj_jacSite(_object(model), _object(data), jacp, None, int(site))


def jac_body(model: int, data: int, jacp: NDArray[np.float64], body: int) -> None:
    """``mj_jacBody``: the translational Jacobian ``(3, nv)`` of body ``body``'s origin into ``jacp``."""
    mujoco.mj_jacBody(_object(model), _object(data), jacp, None, int(body))


def jac_body_full(model: int, data: int, jacp: NDArray[np.float64], jacr: NDArray[np.float64], body: int) -> None:
    """``mj_jacBody``: the translational and rotational Jacobians ``(3, nv)`` each of body ``body``'s origin into
    ``jacp`` and ``jacr``."""
    mujoco.mj_jacBody(_object(model), _object(data), jacp, jacr, int(body))


def jac_dot_full(
    model: int, data: int, jacp_dot: NDArray[np.float64], jacr_dot: NDArray[np.float64], point: NDArray[np.float64], body: int,
) -> None:
    """``mj_jacDot``: the time derivatives ``(3, nv)`` each of the translational and rotational Jacobians of the world
    point ``point`` ``(3,)`` moving with body ``body`` into ``jacp_dot`` and ``jacr_dot``."""
    mujoco.mj_jacDot(_object(model), _object(data), jacp_dot, jacr_dot, point, int(body))


def jac_dot(model: int, data: int, jacp_dot: NDArray[np.float64], point: NDArray[np.float64], body: int) -> None:
    """``mj_jacDot``: the time derivative ``(3, nv)`` of the translational Jacobian of the world point ``point`` ``(3,)``
    moving with body ``body`` into ``jacp_dot``."""
    mujoco.mj_jacDot(_object(model), _object(data), jacp_dot, None, point, int(body))


def _overload_model_data(function: Any, c_call: Any) -> None:
    """Give ``function(model, data)`` its compiled form: the C call ``c_call`` on the two addresses."""

    @overload(function)
    def implementation(model, data):  # type: ignore[no-untyped-def]
        return lambda model, data: c_call(model, data)


for _function, _c_call in ((step, _c_step), (fwd_position, _c_fwd_position), (fwd_velocity, _c_fwd_velocity),
                           (kinematics, _c_kinematics), (com_pos, _c_com_pos)):
    _overload_model_data(_function, _c_call)


@overload(jac_body)
def _jac_body(model, data, jacp, body):  # type: ignore[no-untyped-def]
    return lambda model, data, jacp, body: _c_jac_body(model, data, jacp.ctypes.data, 0, body)


@overload(jac_dot)
def _jac_dot(model, data, jacp_dot, point, body):  # type: ignore[no-untyped-def]
    return lambda model, data, jacp_dot, point, body: _c_jac_dot(model, data, jacp_dot.ctypes.data, 0, point.ctypes.data, body)


@overload(jac_body_full)
def _jac_body_full(model, data, jacp, jacr, body):  # type: ignore[no-untyped-def]
    return lambda model, data, jacp, jacr, body: _c_jac_body(model, data, jacp.ctypes.data, jacr.ctypes.data, body)


@overload(jac_dot_full)
def _jac_dot_full(model, data, jacp_dot, jacr_dot, point, body):  # type: ignore[no-untyped-def]
    return lambda model, data, jacp_dot, jacr_dot, point, body: _c_jac_dot(model, data, jacp_dot.ctypes.data, jacr_dot.ctypes.data,
                                                                            point.ctypes.data, body)


@overload(full_m)
def _full_m(model, data, out):  # type: ignore[no-untyped-def]
    return lambda model, data, out: _c_full_m(model, data, out.ctypes.data)


@overload(jac_site)
def _jac_site(model, data, jacp, site):  # type: ignore[no-untyped-def]
    return lambda model, data, jacp, site: _c_jac_site(model, data, jacp.ctypes.data, 0, site)


# ------------------------------------------------------------ header fields
BAD_VALUE_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADCTRL,
)
"""MuJoCo's warnings after which it has silently reset the simulation or zeroed the input."""


class DataFields:
    """``time``, ``nefc`` and the warnings' counters of one ``MjData`` as arrays over its memory (``time[0]``,
    ``nefc[0]``; ``warning_number[w]`` is ``data.warning[w].number``), for compiled code.

    Raises:
        ModelError: The offsets found do not read what the binding reads (a MuJoCo of another layout).
    """

    def __init__(self, data: mujoco.MjData) -> None:
        self.data = data  # (kept alive: the arrays below are views of its memory)
        time_address = data.energy.ctypes.data - 8  # mjtNum time; mjtNum energy[2];
        self.time = np.ctypeslib.as_array((ctypes.c_double * 1).from_address(time_address))
        counts = data.solver_fwdinv.ctypes.data + 16 + 8 * mujoco.mjtWarning.mjNWARNING + 16 * mujoco.mjtTimer.mjNTIMER
        self.nefc = np.ctypeslib.as_array((ctypes.c_int32 * 1).from_address(counts + 16))  # ncon, ne, nf, nl, nefc
        n_warnings = int(mujoco.mjtWarning.mjNWARNING)
        stats = data.solver_fwdinv.ctypes.data + 16  # mjtNum solver_fwdinv[2]; mjWarningStat warning[mjNWARNING];
        pairs = np.ctypeslib.as_array((ctypes.c_int32 * (2 * n_warnings)).from_address(stats))  # {int lastinfo; int number;}
        self.warning_number = pairs[1::2]
        self._check()

    def _check(self) -> None:
        saved = self.data.time
        try:
            for value in (1.25, -3.5e7):
                self.data.time = value
                if self.time[0] != value:
                    raise ModelError(f"mjData.time is not where this MuJoCo ({mujoco.__version__}) was expected to keep it")
        finally:
            self.data.time = saved
        if int(self.nefc[0]) != int(self.data.nefc):
            raise ModelError(f"mjData.nefc is not where this MuJoCo ({mujoco.__version__}) was expected to keep it")
        for w in BAD_VALUE_WARNINGS:
            stat = self.data.warning[w]
            saved_number = stat.number
            try:
                for value in (3, 0):
                    stat.number = value
                    if int(self.warning_number[w]) != value:
                        raise ModelError(f"mjData.warning is not where this MuJoCo ({mujoco.__version__}) was expected to keep it")
            finally:
                stat.number = saved_number


def check_layout() -> str | None:
    """``None`` when :class:`DataFields` reads this MuJoCo's ``time`` and ``nefc`` right (checked on a hinge held at its
    limit, where ``nefc`` is 1); else why not."""
    xml = """<mujoco><worldbody><body><joint name="j" type="hinge" limited="true" range="0 0.1"/>
    <geom type="sphere" size="0.1" mass="1"/></body></worldbody></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    data.qpos[0] = 0.2
    mujoco.mj_forward(model, data)
    try:
        fields = DataFields(data)
    except ModelError as error:
        return str(error)
    if int(data.nefc) < 1 or int(fields.nefc[0]) != int(data.nefc):
        return f"mjData.nefc is not where this MuJoCo ({mujoco.__version__}) was expected to keep it"
    return None


LAYOUT_PROBLEM = check_layout()
"""Why compiled code cannot read ``time`` and ``nefc`` of this MuJoCo (``None``: it can)."""
