"""Inline MJCF models used by several tests, and the 7-joint arm with torque motors."""

import mujoco

POINT_MASS_3D = """
<mujoco model="point_mass_3d">
  <option timestep="0.002" integrator="Euler" gravity="0 0 -9.81"><flag contact="disable"/></option>
  <worldbody>
    <body name="mass">
      <joint name="x" type="slide" axis="1 0 0" damping="0.4"/>
      <joint name="y" type="slide" axis="0 1 0" damping="0.9"/>
      <joint name="z" type="slide" axis="0 0 1" damping="0.2"/>
      <geom type="sphere" size="0.05" mass="0.7"/>
      <site name="tip"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="x" ctrlrange="-30 30"/>
    <motor joint="y" ctrlrange="-30 30"/>
    <motor joint="z" ctrlrange="-30 30"/>
  </actuator>
</mujoco>
"""

TWO_LINK = """
<mujoco model="two_link">
  <option timestep="0.001" integrator="Euler" gravity="0 0 -9.81"><flag contact="disable"/></option>
  <worldbody>
    <body name="upper" pos="0 0 0">
      <joint name="shoulder" type="hinge" axis="0 1 0" damping="0.3"/>
      <geom type="capsule" fromto="0 0 0 0.5 0 0" size="0.04" mass="1.2"/>
      <body name="lower" pos="0.5 0 0">
        <joint name="elbow" type="hinge" axis="0 1 0" damping="0.15"/>
        <geom type="capsule" fromto="0 0 0 0.4 0 0" size="0.03" mass="0.6"/>
        <site name="tip" pos="0.4 0 0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder" ctrlrange="-40 40"/>
    <motor joint="elbow" ctrlrange="-25 25"/>
  </actuator>
</mujoco>
"""


def panda_with_motors() -> mujoco.MjModel:
    """``models/panda.xml`` with torque motors for its servos and no contacts: each servo's forcerange becomes a motor's
    ctrlrange (87 N m on joints 1-4, 12 N m on 5-7), contacts are disabled and the step is Euler (with implicit damping:
    with motors it is implicitfast's step). The 7-joint arm on which the tests of a form's maths draw random states and
    torques (at random poses the shipped arm's geoms touch, and random targets saturate its servos)."""
    from iclsafe.scenarios import PANDA_MODEL

    spec = mujoco.MjSpec.from_file(str(PANDA_MODEL))
    for actuator in spec.actuators:
        limit = actuator.forcerange.copy()
        actuator.set_to_motor()
        actuator.gear[0] = 1.0
        actuator.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        actuator.ctrlrange = limit
        actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_FALSE
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    return spec.compile()
