"""The compiled path of :class:`~iclsafe.dynamics.EulerLagrangeRowBuilder`: tables built once, kernels per step."""

from __future__ import annotations

from typing import TYPE_CHECKING

import mujoco
import numpy as np

from ..barriers import BodyPosition, Cubic, HalfPlane, JointPositions, KeepOutDisk, Linear, Parabola, SitePosition
from . import _rows_kernels as K
from .rows import BoundContext, ConstraintRows

if TYPE_CHECKING:
    from .euler_lagrange_rows import EulerLagrangeRowBuilder

_COORDINATES = (SitePosition, BodyPosition, JointPositions)
_BARRIERS = {HalfPlane: K.HALF_PLANE, Parabola: K.PARABOLA, KeepOutDisk: K.DISK}
_CLASS_K = {Linear: K.LINEAR, Cubic: K.CUBIC}


class CompiledRows:
    """Static tables of one builder's barrier sets and the per-step buffers of the compiled kernels."""

    @classmethod
    def for_builder(cls, builder: "EulerLagrangeRowBuilder") -> "CompiledRows | None":
        """The compiled path if every barrier, class-K function and coordinate is built in (exact types), else ``None``."""
        for bset in builder.barrier_sets:
            if type(bset.coordinates) not in _COORDINATES or type(bset.gamma) not in _CLASS_K:
                return None
            if bset.barriers[0].dim > 3 or any(type(b) not in _BARRIERS for b in bset.barriers):
                return None
        return cls(builder)

    def __init__(self, builder: "EulerLagrangeRowBuilder") -> None:
        dyn = builder.dynamics
        nv = dyn.model.nv
        sets = builder.barrier_sets
        self.sets = sets
        self._state = -1  # the dynamics update whose kinematics ys/Js/Jdots hold
        self.set_table = np.zeros((len(sets), 9))
        n_rows = builder.n_rows
        self.row_kind = np.zeros(n_rows, dtype=np.int64)
        self.row_params = np.zeros((n_rows, 4))
        self.hinge_masks = np.zeros((len(sets), nv), dtype=np.bool_)
        self.slide_masks = np.zeros((len(sets), nv), dtype=np.bool_)
        self.chain_sets: list[int] = []
        row, coord = 0, 0
        for s, bset in enumerate(sets):
            k = bset.barriers[0].dim
            coords = bset.coordinates
            affine = bool(coords.affine)  # type: ignore[union-attr]
            gamma_kind = _CLASS_K[type(bset.gamma)]
            self.set_table[s] = (row, row + len(bset), coord, k, bset.lift_gain, bset.margin, gamma_kind, bset.gamma.gain, 1.0 if affine else 0.0)  # type: ignore[attr-defined]
            if not affine:
                self.chain_sets.append(s)
                self.hinge_masks[s, coords._hinge_dofs] = True  # type: ignore[union-attr]
                self.slide_masks[s, coords._slide_dofs] = True  # type: ignore[union-attr]
            for barrier in bset.barriers:
                kind = _BARRIERS[type(barrier)]
                self.row_kind[row] = kind
                if kind == K.HALF_PLANE:
                    self.row_params[row, :k] = barrier.normal  # type: ignore[attr-defined]
                    self.row_params[row, k] = barrier.offset  # type: ignore[attr-defined]
                elif kind == K.PARABOLA:
                    self.row_params[row, 0] = barrier.c  # type: ignore[attr-defined]
                else:
                    self.row_params[row, :k] = barrier.center  # type: ignore[attr-defined]
                    self.row_params[row, k] = barrier.radius  # type: ignore[attr-defined]
                row += 1
            coord += k
        self.ys = np.zeros(coord)
        self.Js = np.zeros((coord, nv))
        self.Jdots = np.zeros((coord, nv))
        self.Jdots_a = np.zeros((coord, nv))
        self.reach = np.zeros(len(sets))
        self._slices = [slice(int(t[2]), int(t[2] + t[3])) for t in self.set_table]

    def rows(self, builder: "EulerLagrangeRowBuilder", context: BoundContext) -> ConstraintRows:
        dyn = builder.dynamics
        model, data = dyn.model, dyn.data
        v = dyn.velocity
        if self._state != dyn._updates:  # the kinematics of this state (once per update, not per trust-region attempt)
            self._state = dyn._updates
            for s, bset in enumerate(self.sets):
                y, J, Jdot = dyn.kinematics(bset.coordinates)  # type: ignore[arg-type]
                sl = self._slices[s]
                self.ys[sl] = y
                self.Js[sl] = J
                self.Jdots[sl] = Jdot
        Mt_inv, N_ref, a_ref, v_star, eta_abs, a_abs, delta, d_ref = K.prepare(
            dyn.Mbar, dyn.cbar, dyn.f_known, v, dyn.B, dyn.fixed_inertia, builder._dofs, dyn.implicit, dyn.dt,
            context.theta_ref, context.deviation, context.theta_lower, context.u_spread, context.u_ref, builder._B_norms,
        )
        if self.chain_sets:
            qvel = data.qvel
            qvel[:] = a_ref
            mujoco.mj_comVel(model, data)
            for s in self.chain_sets:
                coords = self.sets[s].coordinates
                self.Jdots_a[self._slices[s]] = coords.evaluate(model, data)[2]  # type: ignore[union-attr]
                self.reach[s] = coords.reach(data)  # type: ignore[union-attr]
            qvel[:] = v
            mujoco.mj_comVel(model, data)
        a, phi, c, h, psi, target, remainder = K.finish(
            Mt_inv, N_ref, a_ref, v_star, eta_abs, a_abs, delta, d_ref,
            dyn.cbar, dyn.f_known, v, dyn.B, builder._dofs, dyn.implicit, dyn.dt,
            float(context.theta_ref[0]), float(context.deviation[0]), context.deviation,
            self.set_table, self.row_kind, self.row_params, self.hinge_masks, self.slide_masks, self.reach,
            self.ys, self.Js, self.Jdots, self.Jdots_a,
        )
        return ConstraintRows(a=a, phi=phi, c=c, h=h, psi=psi, y=self.ys.copy(), target=target, remainder=remainder)
