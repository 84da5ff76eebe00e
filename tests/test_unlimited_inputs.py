"""Motors that ship no ctrlrange: one warning when the model is read, and an infeasible step's input stays within the
filter's documented radius ``relax_radius (1 + ||u_nom||_inf)`` of the nominal, whichever path found it."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from conftest import MODELS
from iclsafe import mjcf
from iclsafe.barriers import BarrierSet, HalfPlane, Linear, SitePosition
from iclsafe.dynamics import EulerLagrangeDynamics
from iclsafe.exceptions import UnlimitedInputWarning
from iclsafe.filter import FilterTuning, SafetyFilter
from iclsafe.parameters import Box


def _unlimited_point_mass():  # type: ignore[no-untyped-def]
    xml = (MODELS / "point_mass.xml").read_text().replace(' ctrlrange="-20 20"', "")
    return mjcf.load_model(xml, is_xml=True)


def test_a_motor_without_ctrlrange_gets_one_warning_naming_it() -> None:
    model = _unlimited_point_mass()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        dynamics = EulerLagrangeDynamics(model, ["x", "y"])
    messages = [str(w.message) for w in caught if issubclass(w.category, UnlimitedInputWarning)]
    assert [m.split(" has no ctrlrange")[0] for m in messages] == ["actuator 'fx'", "actuator 'fy'"]
    assert all("\n" not in m and "relax_radius" in m and 'ctrlrange="lo hi"' in m for m in messages)
    assert np.all(np.isinf(dynamics.u_lower)) and np.all(np.isinf(dynamics.u_upper))


@pytest.mark.parametrize("relax_radius", [0.5, 2.0])
def test_an_infeasible_step_with_unlimited_motors_stays_within_the_radius(relax_radius: float) -> None:
    """A corridor of zero width (x <= 0.1 and x >= 0.1) entered at 0.05 m/s: the step must end with x' = 0.1 for every
    mass in [1, 3] kg, which no one force does (infeasible). The input that misses least, about -50 N (a = -v/dt on the
    middle mass), is far outside the radius; the filter applies an input inside it and reports the misses there. (Every
    path of an infeasible step ends inside the radius: the relaxed QP by its box, the others by a last clip with the rows
    built at the clipped input.) A ready-made MuJoCo scenario's filter uses the radius 1."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnlimitedInputWarning)
        model = _unlimited_point_mass()
        dynamics = EulerLagrangeDynamics(model, ["x", "y"])
    corridor = BarrierSet([HalfPlane([1.0, 0.0], 0.1, name="right"), HalfPlane([-1.0, 0.0], -0.1, name="left")],
                          SitePosition("center", "xy"), gamma=Linear(2.0), lift_gain=2.0)
    builder = dynamics.bind([corridor])
    box = Box([1.0, 0.0, 0.0], [3.0, 1.0, 1.0])
    filt = SafetyFilter(box, dynamics.u_lower, dynamics.u_upper, mode="robust", tuning=FilterTuning(relax_radius=relax_radius))
    dynamics.update(np.array([0.1, 0.0]), np.array([0.05, 0.0]), 0.0)
    u_nom = np.array([1.0, -3.0])
    result = filt(builder, u_nom, box.center, float(box.diameter))
    assert result.infeasible
    radius = relax_radius * (1.0 + float(np.abs(u_nom).max()))
    assert np.all(np.abs(result.u - u_nom) <= radius * (1 + 1e-12)), (result.u, radius)
    assert abs(result.u[0] - u_nom[0]) == pytest.approx(radius)  # (the braking force wanted more: clipped at the radius)
    # the step reports the misses of the rows built at the input it applies
    np.testing.assert_allclose(result.rows.u_lin, result.u)
    assert result.slack.max() > 0.0


def test_mujoco_scenarios_use_the_radius_of_one() -> None:
    from iclsafe.scenarios import point_mass
    from iclsafe.scenarios.assembly import MUJOCO_RELAX_RADIUS

    assert MUJOCO_RELAX_RADIUS == 1.0
    assert point_mass(mode="robust").loop.safety_filter.relax_radius == MUJOCO_RELAX_RADIUS


def test_the_feasibility_oracle_and_a_non_finite_nominal_raise_no_warning_without_input_limits() -> None:
    """With no input box the oracle starts its search at 0 and the filter's fallback target is 0, each without the
    ``invalid value encountered in add`` that ``0.5 (-inf + inf)`` gave: warnings are errors here."""
    from iclsafe.feasibility import FeasibilityOracle

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UnlimitedInputWarning)
        model = _unlimited_point_mass()
        dynamics = EulerLagrangeDynamics(model, ["x", "y"])
    walls = BarrierSet([HalfPlane([1.0, 0.0], 0.5, name="right")], SitePosition("center", "xy"), gamma=Linear(4.0), lift_gain=4.0)
    oracle = FeasibilityOracle([model], [walls], dynamics.u_lower, dynamics.u_upper)
    filt = SafetyFilter(Box([1.0, 0.0, 0.0], [3.0, 1.0, 1.0]), dynamics.u_lower, dynamics.u_upper, mode="robust")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        found = oracle.check(np.zeros(2), np.array([1.0, 0.0]))
        target, fault = filt._target(np.array([np.nan, 1.0]))
    assert found.feasible and np.all(np.isfinite(found.u)) and found.margin >= 0.0
    np.testing.assert_array_equal(target, [0.0, 0.0])
    assert fault is not None and "non-finite nominal input [nan, 1.0]" in fault
