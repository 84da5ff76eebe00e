<mujoco model="two_link_arm">
  <!-- Planar two-link arm in the vertical x-z plane, gravity on: the truth the plant simulates.
       The estimator, filter and nominal controller never read the masses or dampings below;
       they see a copy with total mass 1 and zero damping (iclsafe.dynamics.EulerLagrangeDynamics).
       Joint ranges are read by the joint-limit barriers, which keep the joints strictly inside
       them so MuJoCo's limit constraint never acts. -->
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="Euler" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <default>
    <geom contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <light pos="0.4 -2 2" dir="0 1 -1"/>
    <geom name="floor" type="plane" pos="0.3 0 -0.8" size="1.2 0.6 0.05" rgba="0.92 0.92 0.92 1"/>
    <geom name="pedestal" type="cylinder" pos="0 0 -0.4" size="0.05 0.4" rgba="0.45 0.45 0.5 1"/>
    <body name="upper_arm" pos="0 0 0">
      <joint name="shoulder" type="hinge" axis="0 1 0" damping="0.4" range="-1.6 1.6"/>
      <geom name="upper_arm" type="capsule" fromto="0 0 0 0.5 0 0" size="0.035" mass="1.2" rgba="0.2 0.4 0.8 1"/>
      <body name="forearm" pos="0.5 0 0">
        <joint name="elbow" type="hinge" axis="0 1 0" damping="0.2" range="-2.6 2.6"/>
        <geom name="forearm" type="capsule" fromto="0 0 0 0.4 0 0" size="0.03" mass="0.6" rgba="0.3 0.6 0.9 1"/>
        <geom name="hand" type="box" pos="0.4 0 0" size="0.03 0.03 0.03" mass="0.2" rgba="0.9 0.5 0.2 1"/>
        <site name="end_effector" pos="0.4 0 0" size="0.015"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder" joint="shoulder" gear="1" ctrlrange="-40 40"/>
    <motor name="elbow" joint="elbow" gear="1" ctrlrange="-25 25"/>
  </actuator>
</mujoco>
