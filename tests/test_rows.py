"""Row builders: binding errors and the nominal model (the rows themselves: tests/test_discrete_rows.py)."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from conftest import MODELS
from iclsafe import mjcf
from iclsafe.barriers import BarrierSet, BodyPosition, Parabola, SitePosition
from iclsafe.dynamics import EulerLagrangeDynamics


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


def test_unknown_or_world_body_lists_the_bodies() -> None:
    from iclsafe import ModelError

    model = mjcf.load_model(MODELS / "point_mass.xml")
    dynamics = EulerLagrangeDynamics(model, ["x", "y"])
    with pytest.raises(ModelError, match=r"body 'nope' does not exist in the model; bodies: \['mass'\]"):
        dynamics.bind([BarrierSet([Parabola(1.0)], BodyPosition("nope", "xy"))])
    with pytest.raises(ModelError, match="is the world body"):
        dynamics.bind([BarrierSet([Parabola(1.0)], BodyPosition("world", "xy"))])


def test_body_origin_and_site_coordinates_agree_where_they_coincide() -> None:
    """The point mass's site sits at its body origin: same y, J (and Jdot) from both maps."""
    model = mjcf.load_model(MODELS / "point_mass.xml")
    dynamics = EulerLagrangeDynamics(model, ["x", "y"])
    site, body = SitePosition("center", "xy"), BodyPosition("mass", "xy")
    site.bind(dynamics.model)
    body.bind(dynamics.model)
    dynamics.update(np.array([0.3, -0.2]), np.array([1.0, 2.0]), 0.0)
    for a, b in zip(site.evaluate(dynamics.model, dynamics.data), body.evaluate(dynamics.model, dynamics.data)):
        np.testing.assert_array_equal(a, b)
    assert site.affine and body.affine
