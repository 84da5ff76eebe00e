"""The lifted constraint rows against finite-difference psi_dot on the true model."""

from __future__ import annotations

import copy

import mujoco
import numpy as np
import pytest
from models import TWO_LINK

from conftest import MODELS
from iclsafe import mjcf
from iclsafe.barriers import BarrierSet, HalfPlane, JointPositions, KeepOutDisk, Linear, Parabola, SitePosition
from iclsafe.dynamics import EulerLagrangeDynamics
from iclsafe.plants import MujocoPlant


def _cases():  # type: ignore[no-untyped-def]
    pm = (MODELS / "point_mass.xml").read_text()
    yield "point_mass", pm, ["x", "y"], [
        BarrierSet([Parabola(1.0), KeepOutDisk([0.3, 0.2], 0.1), HalfPlane([1.0, 1.0], 0.7)],
                   SitePosition("center", "xy"), gamma=Linear(3.0), lift_gain=2.5),
    ]
    yield "two_link", TWO_LINK, ["shoulder", "elbow"], [
        BarrierSet([HalfPlane([0.0, -1.0], 0.6), KeepOutDisk([0.5, -0.4], 0.15)], SitePosition("tip", "xz"),
                   gamma=Linear(2.0), lift_gain=3.0),
        BarrierSet([HalfPlane([1.0], 2.5, name="elbow_max")], JointPositions(["elbow"]), gamma=Linear(1.5), lift_gain=1.0),
    ]


@pytest.mark.parametrize(("name", "xml", "joints", "sets"), list(_cases()), ids=[c[0] for c in _cases()])
def test_row_equals_mass_times_psi_dot_plus_gamma(name: str, xml: str, joints: list[str], sets: list[BarrierSet]) -> None:
    r"""a^T u + phi^T theta = s (psi_dot + gamma(psi)) on the true dynamics, psi_dot by finite differences."""
    model = mjcf.load_model(xml, is_xml=True)
    dynamics = EulerLagrangeDynamics(model, joints)
    dynamics.bind(sets)
    truth = copy.deepcopy(model)
    truth.opt.timestep = 1e-7
    plant = MujocoPlant(truth, joints)
    theta = plant.true_theta()
    gammas = np.concatenate([[s.gamma(np.array([1.0]))[0]] * len(s) for s in sets])  # linear gains
    rng = np.random.default_rng(11)
    for _ in range(25):
        q = rng.uniform(-1.0, 1.0, model.nq)
        v = rng.uniform(-1.5, 1.5, model.nv)
        u = rng.uniform(0.5 * dynamics.u_lower, 0.5 * dynamics.u_upper)
        dynamics.update(q, v, 0.0)
        rows = dynamics.constraint_rows(sets)
        plant.reset(q, v)
        plant.step(u)
        q1, v1 = plant.state()
        dynamics.update(q1, v1, 0.0)
        psi1 = dynamics.constraint_rows(sets).psi
        psi_dot = (psi1 - rows.psi) / truth.opt.timestep
        lhs = rows.a @ u + rows.phi @ theta + rows.c
        rhs = theta[0] * (psi_dot + gammas * rows.psi)
        np.testing.assert_allclose(lhs, rhs, rtol=1e-4, atol=1e-4 * (1 + np.abs(rhs).max()))


def test_rows_need_coordinates_for_a_mujoco_model() -> None:
    from iclsafe import ConfigurationError

    model = mjcf.load_model(MODELS / "point_mass.xml")
    dynamics = EulerLagrangeDynamics(model, ["x", "y"])
    with pytest.raises(ConfigurationError, match="has no coordinates"):
        dynamics.bind([BarrierSet([Parabola(1.0)])])


def test_unknown_site_lists_the_sites() -> None:
    from iclsafe import ModelError

    model = mjcf.load_model(MODELS / "point_mass.xml")
    dynamics = EulerLagrangeDynamics(model, ["x", "y"])
    with pytest.raises(ModelError, match=r"site 'nope' does not exist in the model; sites: \['center'\]"):
        dynamics.bind([BarrierSet([Parabola(1.0)], SitePosition("nope", "xy"))])


def test_nominal_model_hides_the_true_mass_and_damping() -> None:
    model = mjcf.load_model(MODELS / "point_mass.xml")
    dynamics = EulerLagrangeDynamics(model, ["x", "y"])
    assert mujoco.mj_getTotalmass(dynamics.model) == pytest.approx(1.0)
    assert np.all(dynamics.model.dof_damping == 0.0)
    dynamics.update(np.zeros(2), np.zeros(2), 0.0)
    np.testing.assert_allclose(dynamics.mass_matrix(), np.eye(2))
