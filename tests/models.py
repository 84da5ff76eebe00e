"""Inline MJCF models used by several tests."""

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
