"""Bring your own MJCF: a new model under the filter from the public API only (nothing in iclsafe/ changes).

The model is an inline three-axis point mass with gravity: three slide joints, three
motors, unknown mass and three unknown dampings; the safe set is a box floor and ceiling
plus a keep-out ball, written on a site in 3-D.
"""

from __future__ import annotations

import numpy as np
import pytest

from iclsafe import ModelError
from iclsafe.barriers import BarrierSet, HalfPlane, KeepOutDisk, Linear, SitePosition
from iclsafe.control import ComputedTorque, EllipticSpiral, Reference, ReferenceSample
from iclsafe.mjcf import load_model
from iclsafe.parameters import Box
from iclsafe.scenarios import EstimatorSettings, ModelSpec, mujoco_scenario

XML = """
<mujoco model="hover_mass">
  <option timestep="0.001" integrator="Euler" gravity="0 0 -9.81"><flag contact="disable"/></option>
  <worldbody>
    <body name="puck" pos="0 0 0">
      <joint name="px" type="slide" axis="1 0 0" damping="0.5"/>
      <joint name="py" type="slide" axis="0 1 0" damping="0.9"/>
      <joint name="pz" type="slide" axis="0 0 1" damping="0.3"/>
      <geom type="sphere" size="0.05" mass="1.2"/>
      <site name="tip"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="px" ctrlrange="-30 30"/>
    <motor joint="py" ctrlrange="-30 30"/>
    <motor joint="pz" ctrlrange="-40 40"/>
  </actuator>
</mujoco>
"""


class Helix(Reference):
    """An ellipse in x-y that also bobs in z: it leaves the box and crosses the ball."""

    dim = 3

    def __init__(self) -> None:
        self.planar = EllipticSpiral(radii=(0.6, 0.6), omega=1.0, growth=0.25, max_scale=1.0)

    def __call__(self, t: float) -> ReferenceSample:
        p = self.planar(t)
        z, dz, ddz = 0.45 * np.sin(0.7 * t), 0.45 * 0.7 * np.cos(0.7 * t), -0.45 * 0.49 * np.sin(0.7 * t)
        return ReferenceSample(np.append(p.position, z), np.append(p.velocity, dz), np.append(p.acceleration, ddz))


def build(mode: str, xml: str = XML):  # type: ignore[no-untyped-def]
    barriers = BarrierSet(
        [
            HalfPlane([0.0, 0.0, 1.0], 0.3, name="ceiling"),  # z <= 0.3
            HalfPlane([0.0, 0.0, -1.0], 0.2, name="floor"),  # z >= -0.2
            HalfPlane([1.0, 0.0, 0.0], 0.45, name="side"),  # x <= 0.45
            KeepOutDisk([-0.42, 0.42, 0.0], 0.12, name="ball"),
        ],
        SitePosition("tip", "xyz"),
        gamma=Linear(6.0),  # with gravity between a floor and a ceiling, the robust rows need
        lift_gain=6.0,  # gamma * lambda * gap > (s_hi - s_lo) g to stay feasible at rest
    )

    return mujoco_scenario(
        "hover_mass",
        ModelSpec(load_model(xml, is_xml=True), ["px", "py", "pz"], initial_q=[0.0, 0.0, 0.0]),
        [barriers],
        ComputedTorque(Helix(), kp=16.0, kd=8.0),
        Box([0.8, 0.0, 0.0, 0.0], [2.0, 1.5, 1.5, 1.5]),
        mode=mode,
        estimator=EstimatorSettings(window=0.1, sample_period=0.01, gain=2.0),
    )


@pytest.mark.parametrize("mode", ["icl", "robust"])
def test_inline_model_keeps_the_safety_invariants(mode: str) -> None:
    scenario = build(mode)
    result = scenario.run(30.0)
    s = result.summary
    assert s.theta_names == ["mass", "damping_px", "damping_py", "damping_pz"]
    assert s.theta_true == pytest.approx([1.2, 0.5, 0.9, 0.3])
    assert s.barrier_violation_steps == 0 and s.max_barrier < 0
    assert s.infeasible_steps == 0
    assert s.bound_violation_steps == 0
    assert s.filter_active_fraction > 0.2  # the reference leaves the set: the filter really works
    if mode == "icl":
        assert s.theta_error_final <= 1e-6 * s.theta_error_initial


def test_an_unactuated_barrier_direction_is_refused() -> None:
    """Without a motor on z (and no damping there) the floor and ceiling rows have no input: refused at the start."""
    xml = XML.replace('<motor joint="pz" ctrlrange="-40 40"/>', "").replace('axis="0 0 1" damping="0.3"', 'axis="0 0 1"')
    from iclsafe import mjcf

    with pytest.raises(ModelError, match="barrier 'ceiling' cannot be influenced by the inputs"):
        scenario = mujoco_scenario(
            "no_z_motor", ModelSpec(mjcf.load_model(xml, is_xml=True), ["px", "py"], initial_q=[0.0, 0.0, 0.0]),
            build("icl").loop.barrier_sets, build("icl").loop.controller,
            Box([0.8, 0.0, 0.0], [2.0, 1.5, 1.5]),
        )
        scenario.run(0.1)


def test_the_grouped_settings_refuse_a_wrong_kind_in_one_line_naming_it() -> None:
    """The model and its unknowns come as one ModelSpec and the filter's knobs as FilterSettings / FilterTuning: the old
    flat call (a model where the spec goes), a tuning that is not one, or a knob out of range is refused with the name."""
    from iclsafe import ConfigurationError
    from iclsafe.filter import FilterTuning, SafetyFilter
    from iclsafe.scenarios import FilterSettings

    model = load_model(XML, is_xml=True)
    args = ([], ComputedTorque(Helix(), kp=16.0, kd=8.0), Box([0.8, 0.0, 0.0, 0.0], [2.0, 1.5, 1.5, 1.5]))
    with pytest.raises(ConfigurationError, match=r"^spec must be a ModelSpec \(the model, its unknowns and its start\), got MjModel"):
        mujoco_scenario("old_style", model, *args)  # type: ignore[arg-type]
    with pytest.raises(ConfigurationError, match="^filter_settings must be a FilterSettings, got dict"):
        mujoco_scenario("bad", ModelSpec(model, ["px", "py", "pz"], initial_q=[0.0] * 3), *args, filter_settings={"solver": "piqp"})  # type: ignore[arg-type]
    with pytest.raises(ConfigurationError, match="^tuning must be a FilterTuning, got dict"):
        SafetyFilter(Box([1.0], [2.0]), [-1.0], [1.0], tuning={"linearisations": 3})  # type: ignore[arg-type]
    with pytest.raises(ConfigurationError, match=r"^active_tolerance must be finite and >= 0, got -1\.0"):
        FilterTuning(active_tolerance=-1.0)
    with pytest.raises(ConfigurationError, match=r"^linearisations must be a whole number >= 1, got 2\.5"):
        FilterTuning(linearisations=2.5)  # type: ignore[arg-type]
    assert FilterSettings().solver == "projection" and FilterTuning().linearisations == 5
