<mujoco model="light_arm">
  <!-- A light, heavily damped three-link arm in the vertical x-z plane, stepped at 20 ms:
       the kind of model the discrete-step rows must be sound for (iclsafe issue 8).
       Links under 0.2 kg; joint armature larger than the wrist's own inertia; joint damping
       of the order of the arm's inertia per second; the shoulder and elbow are driven through
       fixed tendons (constant moment arms, the elbow tendon also pulls on the wrist); the
       wrist has known damping and a spring (not declared uncertain: known terms).
       Implicit joint damping (MuJoCo's default eulerdamp) as shipped.
       The truth the plant simulates: the controller sees a copy with total mass 1 and the
       declared uncertain dampings (shoulder, elbow) set to 0. -->
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.02" integrator="Euler" gravity="0 0 -9.81">
    <flag contact="disable"/>
  </option>
  <default>
    <geom contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <light pos="0.2 -1.5 1.5" dir="0 1 -1"/>
    <geom name="floor" type="plane" pos="0.2 0 -0.45" size="0.7 0.4 0.02" rgba="0.92 0.92 0.92 1"/>
    <body name="upper_arm" pos="0 0 0">
      <joint name="shoulder" type="hinge" axis="0 1 0" damping="0.12" armature="0.004" range="-1.5 1.5"/>
      <geom name="upper_arm" type="capsule" fromto="0 0 0 0.22 0 0" size="0.015" mass="0.15" rgba="0.2 0.4 0.8 1"/>
      <body name="forearm" pos="0.22 0 0">
        <joint name="elbow" type="hinge" axis="0 1 0" damping="0.06" armature="0.003" range="-2.4 2.4"/>
        <geom name="forearm" type="capsule" fromto="0 0 0 0.18 0 0" size="0.012" mass="0.1" rgba="0.3 0.6 0.9 1"/>
        <body name="hand" pos="0.18 0 0">
          <joint name="wrist" type="hinge" axis="0 1 0" damping="0.02" armature="0.001" stiffness="0.05" range="-1.2 1.2"/>
          <geom name="hand" type="capsule" fromto="0 0 0 0.06 0 0" size="0.01" mass="0.04" rgba="0.9 0.5 0.2 1"/>
          <site name="tip" pos="0.06 0 0" size="0.008"/>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon>
    <fixed name="shoulder_cable">
      <joint joint="shoulder" coef="1"/>
    </fixed>
    <fixed name="elbow_cable">
      <joint joint="elbow" coef="1"/>
      <joint joint="wrist" coef="-0.3"/>
    </fixed>
  </tendon>
  <actuator>
    <motor name="shoulder" tendon="shoulder_cable" gear="1" ctrlrange="-1.2 1.2"/>
    <motor name="elbow" tendon="elbow_cable" gear="1" ctrlrange="-0.6 0.6"/>
    <motor name="wrist" joint="wrist" gear="0.5" ctrlrange="-0.4 0.4"/>
  </actuator>
</mujoco>
