r"""A MuJoCo model whose unknowns are the inertial parameters of declared bodies and the dampings of declared joints.

.. math::  M_e(\theta)\,a = B u + f_0 - C\,\theta, \qquad
           M_e(\theta) = M_f + \textstyle\sum_j \theta_j M_j,

``theta`` = the declared bodies' parameters (:mod:`iclsafe.dynamics.body_inertia`: 1, 4 or 10 per body) followed
by the dampings ``d`` of the uncertain joints. This is MuJoCo's Euler step (implicit damping by default) written
affine in ``theta``:

- ``M_f`` = the mass matrix of every *other* inertia (``mj_fullM`` less the declared parameters' part at the
  model's values, which is exact since ``M`` is linear in them), with the known part of the declared bodies (the
  ``I_o`` of a ``"mass+com"`` body), armature and ``I dt D_known`` (``I = 1`` with implicit damping);
- ``M_j`` = the inertia of one body parameter (:meth:`~iclsafe.dynamics.BodyRegressor.inertia_terms`), or
  ``I dt e_k e_k^T`` for the damping of dof ``k``;
- ``C`` = the bias (Coriolis, centrifugal, gravity) of one body parameter per column, or ``v_k e_k`` for a damping;
- ``f_0`` = the known passive force (springs, known dampers) and the servos' force at ctrl 0 (:func:`~iclsafe.mjcf.servo_terms`)
  minus the bias of every other inertia.

Unlike the total-mass form of :class:`~iclsafe.dynamics.EulerLagrangeDynamics`, ``M_e`` is not a multiple of one
matrix plus a known part: a payload's mass and centre of mass change the inertia of every joint differently. The
rows for this form are :class:`~iclsafe.dynamics.RigidBodyRowBuilder`.

**ICL data, exact in discrete time.** One step multiplied by ``dt`` is
``sum_j theta_j (M_j Delta v + dt C_j) = dt (B u + f_0) - M_f Delta v`` (``Delta v = v_{k+1} - v_k``): the increment
``z_k = Y_k theta`` with ``Y_k = [M_j Delta v + dt C_j]_j``, exact to round-off against MuJoCo's integrator.

**Theta.** A box in these coordinates contains parameters that are not physically consistent (the box hull of a
mass range and a centre-of-mass box has points with ``h / m`` outside the centre-of-mass box, or an inertia that
breaks the triangle inequalities). That is allowed: the estimate is projected onto the box, and the rows need only
``M_e(theta)`` positive definite over the parameters the certificate allows, which they check at every step
(``mu > 0`` in :mod:`~iclsafe.dynamics.rigid_body_rows`). The truth itself is checked when it is written
(:func:`~iclsafe.dynamics.set_body_parameters`). :func:`payload_box` builds such a box from what a user knows.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import mjcf
from ..barriers import BarrierSet
from ..exceptions import ConfigurationError
from .. import mujoco_calls
from . import _body_kernels as BK
from .body_inertia import BodyRegressor, body_parameters, body_sources
from .dynamics import Dynamics
from .mujoco_state import MujocoState
from ..rows import RowBuilder


@dataclass(frozen=True)
class PayloadSet:
    """The physically consistent payloads of one body (the payload form's parameter set).

    Attributes:
        body: The body that carries the payload (its ten parameters are ``theta[:10]``).
        own: The body's own parameters without payload, shape ``(10,)`` (``pi`` of
            :mod:`iclsafe.dynamics.body_inertia`; ``pi = own + pi_payload``).
        mass: The payload's mass range ``(lo, hi)`` [kg], ``0 <= lo <= hi``.
        com_lower, com_upper: Its centre-of-mass box in the body frame [m], shape ``(3,)`` each.
        max_moment: The most any principal moment about its centre of mass may be [kg m^2].
    """

    body: str
    own: NDArray[np.float64]
    mass: tuple[float, float]
    com_lower: tuple[float, float, float]
    com_upper: tuple[float, float, float]
    max_moment: float = 0.0

    def box(
        self, mass: tuple[float, float] | None = None, com: tuple[ArrayLike, ArrayLike] | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(lower, upper)`` of the body's ten parameters, shape ``(10,)`` each, over these payloads with their mass
        restricted to ``mass`` [kg] and their centre of mass to the box ``com = (lower, upper)`` [m] (defaults: the
        whole ranges): :func:`payload_only_box` plus :attr:`own`."""
        com_lower, com_upper = (self.com_lower, self.com_upper) if com is None else com
        lo, hi = payload_only_box(self.mass if mass is None else mass, com_lower, com_upper, max_moment=self.max_moment)
        return lo + self.own, hi + self.own



class RigidBodyDynamics(MujocoState, Dynamics):
    """The controller's model of an MJCF whose declared bodies' inertia and declared joints' dampings are unknown.

    Args:
        model: The MJCF as compiled (the truth). The nominal copy keeps its structure and every known term; the
            declared bodies' unknown parts are taken out of its mass matrix and bias exactly, at every update (the
            model's own values of them serve only as that cancelled reference and as the fixed part of the
            ``"mass"`` and ``"mass+com"`` options: the shape and the ``I_o`` they keep).
        uncertain_bodies: ``{body: "mass" | "mass+com" | "full"}`` (:data:`~iclsafe.dynamics.body_inertia.OPTIONS`).
        uncertain_joints: Joints whose viscous damping is unknown.
        inertia_floor: Parameters whose effective inertia the truth's is never below, ``M_e(theta) >= M_e(floor)``,
            shape ``(p,)``: e.g. the body without its payload and the least dampings (the truth is then the floor
            plus a physically consistent payload, whose inertia is positive semi-definite, and more damping). An
            assumption about the truth like ``Theta`` itself; it lets the rows bound the gap when the allowed
            parameters are wide (:mod:`~iclsafe.dynamics.rigid_body_rows`). ``None``: not assumed.
        payload: The consistent payloads of the one ``"full"`` body (the truth's is one of them; ``Theta``'s box also
            holds inconsistent parameters): with it, the box rows cover them by pieces of the payload's mass
            (:meth:`RigidBodyRowBuilder.box_rows`). ``None``: no box rows.

    Raises:
        ModelError: The model has features outside the declared form, or a body or joint does not exist.
        ConfigurationError: No body declared, or an option not in ``OPTIONS``.
    """

    def __init__(
        self, model: mujoco.MjModel, uncertain_bodies: Mapping[str, str], uncertain_joints: Sequence[str] = (),
        *, inertia_floor: ArrayLike | None = None, payload: PayloadSet | None = None,
    ) -> None:
        if isinstance(uncertain_joints, str):
            uncertain_joints = [uncertain_joints]
        if not uncertain_bodies:
            raise ConfigurationError("uncertain_bodies is empty; name at least one body, e.g. {'link7': 'full'}")
        mjcf.check_supported(model, uncertain_joints)
        known = mjcf.known_terms(model, uncertain_joints)
        self.regressor = BodyRegressor(model, uncertain_bodies)
        nominal = copy.deepcopy(model)
        nominal.dof_armature[:] = 0.0
        if nominal.ntendon:
            nominal.tendon_armature[:] = 0.0
        nominal.dof_damping[known.uncertain_dofs] = 0.0
        data = mujoco.MjData(nominal)
        mujoco.mj_setConst(nominal, data)
        self.model, self.data, self.known = nominal, data, known
        self.uncertain_bodies = dict(uncertain_bodies)
        self.uncertain_joints = tuple(uncertain_joints)
        self._dofs = self._dofs_int = np.asarray(known.uncertain_dofs, dtype=np.int64)
        self.n_body_parameters = self.regressor.dim
        # the declared bodies' parameters in the nominal copy: MuJoCo's M and bias include them, and update() takes
        # them out again exactly (M_f = fullM - sum_j reference_j M_j), so that MuJoCo's own factorisation of M stays
        # positive definite (a body with its inertia removed can leave a joint with none)
        self._reference = true_parameters(nominal, uncertain_bodies, ())
        self.theta_names = (*self.regressor.names, *(f"damping_{j}" for j in self.uncertain_joints))
        self._read_actuation(nominal)
        self.inertia_floor = None if inertia_floor is None else np.asarray(inertia_floor, dtype=float)
        if self.inertia_floor is not None and self.inertia_floor.shape != (len(self.theta_names),):
            raise ConfigurationError(
                f"inertia_floor has {self.inertia_floor.size} values but theta has {len(self.theta_names)} {list(self.theta_names)}"
            )
        if payload is not None and (list(uncertain_bodies.items()) != [(payload.body, "full")]):
            raise ConfigurationError(
                f"payload is for body {payload.body!r} in the 'full' form only; uncertain_bodies is {dict(uncertain_bodies)}"
            )
        if payload is not None:
            if np.shape(payload.own) != (10,) or not np.all(np.isfinite(payload.own)):
                raise ConfigurationError(f"payload.own must be 10 finite numbers, got {np.asarray(payload.own).tolist()}")
            payload.box()  # (its ranges checked now, not on the first step that needs them)
        self.payload = payload
        self.implicit = 1.0 if known.implicit_damping else 0.0
        nv, p = nominal.nv, len(self.theta_names)
        # servos: a known force at ctrl 0 and, under implicitfast, their velocity gain in the fixed inertia (as in
        # EulerLagrangeDynamics)
        self.fixed_inertia = known.armature + self.implicit * self.dt * np.diag(known.damping) + self._read_servos(nominal)
        self.M_f = np.zeros((nv, nv))
        self.f_0 = np.zeros(nv)
        self.M_theta = np.zeros((p, nv, nv))
        self.C_theta = np.zeros((nv, p))
        for col, dof in enumerate(self._dofs, start=self.n_body_parameters):
            self.M_theta[col, dof, dof] = self.implicit * self.dt
        self._qpos = data.qpos
        self._v = np.zeros(nv)
        self._update_args: BK.RigidUpdate | None = None
        self._Y = np.zeros((nv, p))
        self._updates = 0
        self._kinematics: dict[object, tuple[int, tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]]] = {}

    # ----------------------------------------------------------------- state
    def update(self, q: NDArray[np.float64], v: NDArray[np.float64], t: float) -> None:
        data = self.data
        data.qpos[:] = q
        data.qvel[:] = v
        self._v[:] = v
        BK.rigid_update(self._update_arguments())  # (MuJoCo's stages, M_f, M_theta, C_theta and f_0 but the servos')
        self._update_servos(self.f_0)
        self._updates += 1

    def __getstate__(self) -> dict[str, object]:
        """The state without the update's packed arguments (handles and views of this object's data, meaningless in a
        copy or another process: they are made again at the first update)."""
        state = dict(self.__dict__)
        state["_update_args"] = None
        return state

    def _update_arguments(self) -> BK.RigidUpdate:
        """What :func:`~iclsafe.dynamics._body_kernels.rigid_update` reads and writes: this object's arrays and its nominal
        data's handle and views (made at the first update of this object, and again if its data was replaced)."""
        args, data = self._update_args, self.data
        if args is None or args.data != mujoco_calls.handle(data):
            nominal = self.model
            args = self._update_args = BK.RigidUpdate(
                mujoco_calls.handle(nominal), mujoco_calls.handle(data), body_sources(nominal, data), BK.jacobian_work(nominal.nv),
                self.regressor.table, self.regressor.known_table, np.ascontiguousarray(self._reference, dtype=float), self._dofs_int,
                self._v, self.M_f, self.M_theta, self.C_theta, self.f_0, np.ascontiguousarray(self.fixed_inertia, dtype=float),
                data.qfrc_passive, data.qfrc_bias,
            )
        return args

    def effective_inertia(self, theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """``M_e(theta) = M_f + sum_j theta_j M_j`` at the last update, shape ``(nv, nv)``."""
        return self.M_f + np.tensordot(np.asarray(theta, dtype=float), self.M_theta, axes=1)

    # ------------------------------------------------------------- controller
    def inverse_dynamics(self, command: NDArray[np.float64], theta: NDArray[np.float64]) -> NDArray[np.float64]:
        """``u = B^+ (M_e(theta) qddot + C theta - f_0)``: the input whose Euler step realises ``qddot``
        (:func:`~iclsafe.dynamics._body_kernels.rigid_inverse_dynamics`, also the compiled chunk's)."""
        return np.asarray(BK.rigid_inverse_dynamics(self.M_f, self.M_theta, self.C_theta, self.f_0, self._B_pinv,
                                                    np.ascontiguousarray(theta, dtype=float), np.ascontiguousarray(command, dtype=float)))

    # ------------------------------------------------------------------ rows
    def bind(self, barrier_sets: Sequence[BarrierSet], *, compiled: bool = True) -> RowBuilder:
        from .rigid_body_rows import RigidBodyRowBuilder

        return RigidBodyRowBuilder(self, barrier_sets, compiled=compiled)

    # ------------------------------------------------------------------- ICL
    def icl_increment(
        self, u: NDArray[np.float64], q_next: NDArray[np.float64], v_next: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        z = BK.rigid_increment(self.M_f, self.M_theta, self.C_theta, self.f_0, self.B, self.dt, self._v,
                               np.ascontiguousarray(v_next, dtype=float), np.ascontiguousarray(u, dtype=float), self._Y)
        return self._Y, z

    # ------------------------------------------------------------------ truth
    def true_theta(self, model: mujoco.MjModel) -> NDArray[np.float64]:
        """``theta`` as written in ``model`` (a model of the same structure: the truth), shape ``(p,)``.

        For evaluation only (summaries, ``oracle``, the certificate's checks). A ``"mass"`` body gives its mass; a
        ``"mass+com"`` body its ``(m, m c)`` (its ``I_o`` must be the one this model keeps, else the data would not be
        exact: refused).
        """
        return true_parameters(model, self.uncertain_bodies, self.uncertain_joints, reference=self.regressor.known)


def true_parameters(
    model: mujoco.MjModel, uncertain_bodies: Mapping[str, str], uncertain_joints: Sequence[str],
    *, reference: Mapping[str, NDArray[np.float64]] | None = None,
) -> NDArray[np.float64]:
    """``theta`` of :class:`RigidBodyDynamics` as written in ``model``: per body its parameters by option, then the
    uncertain joints' dampings.

    Raises:
        ConfigurationError: With ``reference`` (each body's ``pi`` the controller's model keeps), a ``"mass"`` body
            whose parameters are not a multiple of the reference's, or a ``"mass+com"`` body whose ``I_o`` differs
            from it: the truth is outside the declared form.
    """
    out: list[float] = []
    for body, option in uncertain_bodies.items():
        pi = body_parameters(model, body)
        known = None if reference is None else reference[body]
        if option == "full":
            out += pi.tolist()
        elif option == "mass+com":
            if known is not None and not np.allclose(pi[4:], known[4:], rtol=1e-9, atol=1e-12):
                raise ConfigurationError(
                    f"body {body!r} (option 'mass+com'): its inertia about the body frame {pi[4:].tolist()} is not the "
                    f"model's {known[4:].tolist()}; declare it 'full' to learn it"
                )
            out += pi[:4].tolist()
        else:
            if known is not None and not np.allclose(pi / pi[0], known / known[0], rtol=1e-9, atol=1e-12):
                raise ConfigurationError(
                    f"body {body!r} (option 'mass'): its centre of mass or inertia is not the model's scaled by its mass; "
                    "declare it 'mass+com' or 'full'"
                )
            out.append(float(pi[0]))
    dofs = mjcf.uncertain_dofs(model, uncertain_joints)
    return np.array(out + model.dof_damping[dofs].astype(float).tolist())


def payload_box(
    model: mujoco.MjModel,
    body: str,
    mass: tuple[float, float],
    com_lower: ArrayLike,
    com_upper: ArrayLike,
    *,
    max_moment: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The box of the ten parameters (``"full"``) of ``body`` carrying an unknown payload, ``(lower, upper)``: the
    body's own parameters (the model's) plus :func:`payload_only_box`.

    Raises:
        ConfigurationError: A negative or reversed mass range, a reversed centre box, or a negative ``max_moment``.
    """
    lower, upper = payload_only_box(mass, com_lower, com_upper, max_moment=max_moment)
    own = body_parameters(model, body)
    return own + lower, own + upper


def payload_only_box(
    mass: tuple[float, float], com_lower: ArrayLike, com_upper: ArrayLike, *, max_moment: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The box of a payload's ten parameters alone, ``(lower, upper)`` (``pi_payload`` of the sum below).

    The payload: mass in ``mass`` [kg] (``0 <= lo <= hi``), centre of mass in the box ``[com_lower, com_upper]`` [m]
    of the body frame, principal moments about its centre of mass at most ``max_moment`` [kg m^2]; the parameters of
    two bodies rigidly joined in one frame add, ``pi = pi_body + pi_payload``. Each entry's range is the range of the payload's entry over those sets: ``m c_i`` over the mass and
    the centre's interval; ``I_o = I_c + m (c^Tc 1 - c c^T)`` entry by entry (the diagonal ``m (c_j^2 + c_k^2) + [0,
    max_moment]``, the products ``-m c_i c_j +- max_moment / 2``). Every consistent payload in those sets lies in the box.

    Raises:
        ConfigurationError: A negative or reversed mass range, a reversed centre box, or a negative ``max_moment``.
    """
    lo_m, hi_m = (float(x) for x in mass)
    c_lo, c_hi = np.asarray(com_lower, dtype=float), np.asarray(com_upper, dtype=float)
    if not (0.0 <= lo_m <= hi_m) or not np.isfinite(hi_m):
        raise ConfigurationError(f"payload mass range {mass!r} must be 0 <= lo <= hi < inf")
    if c_lo.shape != (3,) or c_hi.shape != (3,) or not (c_lo <= c_hi).all() or not np.isfinite([*c_lo, *c_hi]).all():
        raise ConfigurationError(f"payload centre-of-mass box [{c_lo.tolist()}, {c_hi.tolist()}] must be 3 + 3 finite numbers with lower <= upper")
    if not 0.0 <= max_moment < np.inf:
        raise ConfigurationError(f"max_moment must be finite and >= 0, got {max_moment!r}")

    def product_range(*intervals: tuple[float, float]) -> tuple[float, float]:
        corners = [1.0]
        for lo, hi in intervals:
            corners = [x * y for x in corners for y in (lo, hi)]
        return min(corners), max(corners)

    masses = (lo_m, hi_m)
    centre = list(zip(c_lo.tolist(), c_hi.tolist()))
    squares = [(0.0 if lo <= 0.0 <= hi else min(lo * lo, hi * hi), max(lo * lo, hi * hi)) for lo, hi in centre]
    lower, upper = np.zeros(10), np.zeros(10)
    lower[0], upper[0] = masses
    for i in range(3):
        lower[1 + i], upper[1 + i] = product_range(masses, centre[i])
    for col, (i, j) in enumerate(((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2))):
        if i == j:
            a, b = [k for k in range(3) if k != i]
            lo, hi = product_range(masses, (squares[a][0] + squares[b][0], squares[a][1] + squares[b][1]))
            lower[4 + col], upper[4 + col] = lo, hi + max_moment
        else:
            lo, hi = product_range(masses, centre[i], centre[j])
            lower[4 + col], upper[4 + col] = -hi - 0.5 * max_moment, -lo + 0.5 * max_moment
    return lower, upper
