<mujoco model="point_mass">
  <!-- Planar point mass: the truth the plant simulates.
       The estimator, filter and nominal controller never read the mass or the
       dampings below; they see a copy of this model with total mass 1 and zero
       damping (iclsafe.dynamics.NominalModel). -->
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="Euler" gravity="0 0 0">
    <flag contact="disable"/>
  </option>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="1.5 1.5 0.05" pos="0 0 -0.05" rgba="0.92 0.92 0.92 1"/>
    <body name="mass" pos="0 0 0">
      <joint name="x" type="slide" axis="1 0 0" damping="0.8"/>
      <joint name="y" type="slide" axis="0 1 0" damping="0.3"/>
      <geom name="mass" type="sphere" size="0.04" mass="1.5" rgba="0.2 0.4 0.8 1"/>
      <site name="center" pos="0 0 0" size="0.01"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="fx" joint="x" gear="1" ctrlrange="-20 20"/>
    <motor name="fy" joint="y" gear="1" ctrlrange="-20 20"/>
  </actuator>
</mujoco>
