r"""The inertial parameters of a body, and the regressor that makes inverse dynamics linear in them.

**Standard inertial parameters.** A rigid body's inertia enters the equations of motion through
ten numbers, in the body's own frame (origin ``o``, the frame MuJoCo's ``xpos``/``xmat`` give):

.. math::  \pi = (m,\; h_x, h_y, h_z,\; I_{xx}, I_{yy}, I_{zz}, I_{xy}, I_{xz}, I_{yz}),
           \qquad h = m\,c, \qquad I_o = I_c + m\,(c^Tc\,\mathbb 1 - c\,c^T),

with ``c`` the centre of mass and ``I_c`` the rotational inertia about it (both in the body frame;
MuJoCo stores ``m``, ``c`` = ``body_ipos``, and ``I_c`` as principal moments ``body_inertia`` in the
frame ``body_iquat``). Physically consistent parameters have ``m > 0`` and an ``I_c`` whose
principal moments are non-negative and obey the triangle inequalities (``I_1 <= I_2 + I_3`` for each
order), which is what :func:`set_body_parameters` checks.

**The regressor.** With the body's angular velocity ``omega``, angular acceleration ``alpha`` and the
acceleration ``a`` of its origin minus gravity, all in the body frame, Newton-Euler at ``o`` gives the
wrench the body needs,

.. math::  f = m\,a + \alpha\times h + \omega\times(\omega\times h), \qquad
           n = I_o\,\alpha + \omega\times(I_o\,\omega) + h\times a,

linear in ``pi``; the joint forces it takes are ``tau_b = J_p^T R f + J_r^T R n`` (``J_p``, ``J_r`` the
translational and rotational Jacobians of the body's origin, world frame; ``R`` = ``xmat``). So
``tau_b = Y_b(q, v, qacc) pi`` with ``Y_b`` of shape ``(nv, 10)``, built here from MuJoCo's own
kinematics (``mj_jac``, ``mj_jacDot``): ``omega = R^T J_r v``, ``alpha = R^T (J_r qacc + Jdot_r v)``,
``a = R^T (J_p qacc + Jdot_p v - g)``. Summed over the bodies this is MuJoCo's ``mj_rne`` (tested
to round-off against it with random parameters).

**Inertia and bias, affine in pi.** At ``qacc`` the body's joint forces split into ``M_b(pi) qacc + c_b(pi)``
(``c_b = Y_b(q, v, 0) pi``: Coriolis, centrifugal and gravity). With ``P = R^T J_p`` and ``G = R^T J_r`` (the
Jacobians in the body frame) and ``S(h)`` the cross-product matrix,

.. math::  M_b(\pi) = m\,P^TP + G^T S(h) P + P^T S(h)^T G + G^T I_o\,G,

linear in ``pi`` (:meth:`BodyRegressor.inertia_terms` gives one ``(nv, nv)`` matrix per parameter); summed
over the bodies it is ``mj_fullM`` without armature.

**Options per body** (:data:`OPTIONS`): ``"full"`` all ten; ``"mass+com"`` ``(m, h)`` with ``I_o``
the model's (the rest of ``Y_b pi`` is known); ``"mass"`` one scale ``m`` of the model's whole
``pi`` (``pi = m pi_0 / m_0``: the body's density scaled).
"""

from __future__ import annotations

from collections.abc import Mapping

import mujoco
import numpy as np
from numpy.typing import NDArray

from .. import mujoco_calls
from ..exceptions import ConfigurationError, ModelError
from . import _body_kernels as BK

INERTIAL_NAMES = ("m", "mcx", "mcy", "mcz", "Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz")
"""The ten standard inertial parameters, in order (``I`` about the body frame's origin)."""

OPTIONS = {"mass": 1, "mass+com": 4, "full": 10}
"""How many of a body's parameters are unknown, per option."""

_INERTIA_INDEX = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))  # Ixx Iyy Izz Ixy Ixz Iyz


def _body_id(model: mujoco.MjModel, body: str) -> int:
    index = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
    if index <= 0:
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(1, model.nbody)]
        raise ModelError(f"body {body!r} is not a body of the model (other than the world); its bodies are {names}")
    return int(index)


def body_sources(model: mujoco.MjModel, data: mujoco.MjData) -> BK.BodySources:
    """The views of ``data`` and ``model`` the body kernels read (:class:`~iclsafe.dynamics._body_kernels.BodySources`)."""
    return BK.BodySources(data.xpos, data.xmat, data.qvel, model.opt.gravity)


def inertia_matrix(pi: NDArray[np.float64]) -> NDArray[np.float64]:
    """``I_o`` from ``pi[4:10]``, shape ``(3, 3)``."""
    inertia = np.zeros((3, 3))
    for value, (i, j) in zip(pi[4:10], _INERTIA_INDEX):
        inertia[i, j] = inertia[j, i] = value
    return inertia


def body_parameters(model: mujoco.MjModel, body: str) -> NDArray[np.float64]:
    """The body's ``pi`` (module docstring) from the model's mass, ``ipos``, ``iquat`` and ``inertia``, shape ``(10,)``."""
    b = _body_id(model, body)
    m = float(model.body_mass[b])
    c = np.array(model.body_ipos[b], dtype=float)
    flat = np.zeros(9)
    mujoco.mju_quat2Mat(flat, np.array(model.body_iquat[b], dtype=float))
    frame = flat.reshape(3, 3)
    inertia = frame @ np.diag(model.body_inertia[b]) @ frame.T + m * (float(c @ c) * np.eye(3) - np.outer(c, c))
    return np.array([m, *(m * c), *(inertia[i, j] for i, j in _INERTIA_INDEX)])


def set_body_parameters(model: mujoco.MjModel, body: str, pi: NDArray[np.float64], *, tolerance: float = 1e-12) -> None:
    """Write ``pi`` into the model as MuJoCo's mass, ``ipos``, ``iquat`` and principal ``inertia``.

    Raises:
        ConfigurationError: ``pi`` is not physically consistent (``m > 0``; the inertia about the centre of
            mass with non-negative principal moments that obey the triangle inequalities, to ``tolerance``
            relative), named with its values.
    """
    b = _body_id(model, body)
    pi = np.asarray(pi, dtype=float)
    if pi.shape != (10,) or not np.all(np.isfinite(pi)):
        raise ConfigurationError(f"inertial parameters of {body!r} must be 10 finite numbers {INERTIAL_NAMES}, got {pi.tolist()}")
    m = float(pi[0])
    if not m > 0.0:
        raise ConfigurationError(f"inertial parameters of {body!r}: mass must be > 0, got {m!r}")
    c = pi[1:4] / m
    about_com = inertia_matrix(pi) - m * (float(c @ c) * np.eye(3) - np.outer(c, c))
    moments, axes = np.linalg.eigh(0.5 * (about_com + about_com.T))
    scale = tolerance * max(float(np.abs(moments).max()), 1e-300)
    if moments[0] < -scale or moments[2] > moments[0] + moments[1] + scale:
        raise ConfigurationError(
            f"inertial parameters of {body!r} are not physically consistent: the inertia about the centre of mass has "
            f"principal moments {moments.tolist()} (need each >= 0 and each <= the sum of the other two)"
        )
    if np.linalg.det(axes) < 0.0:
        axes[:, 0] = -axes[:, 0]
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(axes).ravel())
    model.body_mass[b] = m
    model.body_ipos[b] = c
    model.body_iquat[b] = quat
    model.body_inertia[b] = np.maximum(moments, 0.0)


class BodyRegressor:
    """``Y(q, v, qacc)`` of the declared bodies' unknown inertial parameters (module docstring).

    Args:
        model: The model (its bodies' parameters are the reference of the ``"mass"`` and ``"mass+com"`` options).
        bodies: ``{body name: option}``, options :data:`OPTIONS`.

    Attributes:
        names: ``"body.m"``, ``"body.mcx"``, ... per unknown, in order.
        known: Per body, the model's ``pi`` (the fixed part of ``"mass+com"``, the direction of ``"mass"``).

    Raises:
        ModelError: A body the model does not have.
        ConfigurationError: An option not in :data:`OPTIONS`.
    """

    def __init__(self, model: mujoco.MjModel, bodies: Mapping[str, str]) -> None:
        self._bodies: list[tuple[str, int, str]] = []
        names: list[str] = []
        self.known: dict[str, NDArray[np.float64]] = {}
        for body, option in bodies.items():
            if option not in OPTIONS:
                raise ConfigurationError(f"uncertain body {body!r}: option {option!r} is not one of {list(OPTIONS)}")
            self._bodies.append((body, _body_id(model, body), option))
            self.known[body] = body_parameters(model, body)
            if option == "mass" and not self.known[body][0] > 0.0:
                raise ConfigurationError(
                    f"uncertain body {body!r}: option 'mass' scales the model's own parameters, but its mass is {float(self.known[body][0])!r}; "
                    "give the body a positive mass in the MJCF or use 'mass+com' or 'full'"
                )
            names += [f"{body}.m"] if option == "mass" else [f"{body}.{n}" for n in INERTIAL_NAMES[: OPTIONS[option]]]
        self.names = tuple(names)
        self.dim = len(names)
        self._work = BK.jacobian_work(model.nv)
        codes = {"mass": BK.MASS, "mass+com": BK.MASS_COM, "full": BK.FULL}
        columns = np.cumsum([0] + [OPTIONS[option] for _, _, option in self._bodies])[:-1]
        self.table = np.array([[body, codes[option], col] for (_, body, option), col in zip(self._bodies, columns)], dtype=np.int64)
        """Per declared body its id, option code and first column (:func:`~iclsafe.dynamics._body_kernels.inertia_terms`)."""
        self.known_table = np.array([self.known[name] for name, _, _ in self._bodies], dtype=float).reshape(-1, 10)
        """The model's ``pi`` of each declared body, in order, ``(b, 10)``."""

    def body_regressor(self, model: mujoco.MjModel, data: mujoco.MjData, body: int, qacc: NDArray[np.float64]) -> NDArray[np.float64]:
        """``Y_b`` of one body (all ten parameters), shape ``(nv, 10)``; ``data`` has positions and velocities
        computed (``mj_fwdPosition``, ``mj_fwdVelocity``) at the state of interest (compiled:
        :func:`~iclsafe.dynamics._body_kernels.body_regressor`)."""
        return np.asarray(BK.body_regressor(
            mujoco_calls.handle(model), mujoco_calls.handle(data), int(body), body_sources(model, data),
            np.ascontiguousarray(qacc, dtype=float), self._work,
        ))

    def inertia_terms(
        self, model: mujoco.MjModel, data: mujoco.MjData
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """``(M_theta, C_theta, M_known, c_known)``: the declared bodies' joint forces at ``qacc`` are
        ``sum_j theta_j (M_theta[j] qacc + C_theta[:, j]) + M_known qacc + c_known`` (the known part: the model's
        ``I_o`` of the ``"mass+com"`` bodies), shapes ``(dim, nv, nv)``, ``(nv, dim)``, ``(nv, nv)``, ``(nv,)``;
        ``data`` as for :meth:`body_regressor`."""
        nv = model.nv
        M_theta, C_theta = np.zeros((self.dim, nv, nv)), np.zeros((nv, self.dim))
        M_known, c_known = np.zeros((nv, nv)), np.zeros(nv)
        BK.inertia_terms(mujoco_calls.handle(model), mujoco_calls.handle(data), body_sources(model, data), self._work, self.table,
                         self.known_table, M_theta, C_theta, M_known, c_known)
        return M_theta, C_theta, M_known, c_known

    def evaluate(self, model: mujoco.MjModel, data: mujoco.MjData, qacc: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(Y, tau_known)``: the declared bodies' joint forces are ``Y theta + tau_known`` (``tau_known`` the
        ``"mass+com"`` bodies' fixed inertia), shapes ``(nv, dim)`` and ``(nv,)``."""
        qacc = np.asarray(qacc, dtype=float)
        Y = np.zeros((model.nv, self.dim))
        known = np.zeros(model.nv)
        col = 0
        for name, body, option in self._bodies:
            full = self.body_regressor(model, data, body, qacc)
            pi0 = self.known[name]
            if option == "full":
                Y[:, col : col + 10] = full
            elif option == "mass+com":
                Y[:, col : col + 4] = full[:, :4]
                known += full[:, 4:] @ pi0[4:]
            else:
                Y[:, col] = full @ (pi0 / pi0[0])
            col += OPTIONS[option]
        return Y, known
