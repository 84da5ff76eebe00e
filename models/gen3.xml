<!--
  A 7-joint arm: the Kinova Gen3 of MuJoCo Menagerie (kinova_gen3/gen3.xml, BSD-3-Clause,
  Copyright (c) 2018 Kinova inc., see models/LICENSE.gen3), adapted for iclsafe:

  - every mesh replaced by a primitive capsule or cylinder from each link's joint to the next
    (drawing only: contype/conaffinity 0, contacts disabled); the inertials (mass, centre of mass,
    principal axes, principal moments) are the shipped ones, unchanged;
  - the shipped <position> servos (kp 2000 / 500, kv 100 / 50, forcerange +-105 N m on joints 1-4
    and +-52 N m on joints 5-7) replaced by torque <motor>s whose ctrlrange is that forcerange;
  - the integrator set from the shipped implicitfast to Euler (the method's data equation and rows
    are exact for MuJoCo's Euler step); the 2 ms step (MuJoCo's default, the shipped file sets
    none), the joint ranges (joints 2, 4 and 6 limited, 1, 3, 5 and 7 continuous) and the joints'
    armature and damping (none: 0 and 0) are as shipped;
  - the shipped keyframes "home" and "retract" (qpos only), and the site "pinch_site" kept; the
    wrist camera left out.
-->
<mujoco model="gen3">
  <compiler angle="radian" autolimits="true"/>

  <option integrator="Euler" timestep="0.002">
    <flag contact="disable"/>
  </option>

  <default>
    <default class="gen3">
      <geom type="capsule" size="0.045" contype="0" conaffinity="0" rgba="0.75294 0.75294 0.75294 1"/>
      <default class="large_actuator">
        <motor ctrlrange="-105 105"/>
      </default>
      <default class="small_actuator">
        <motor ctrlrange="-52 52"/>
        <geom size="0.035"/>
      </default>
    </default>
  </default>

  <worldbody>
    <light name="top" pos="0 0 2" mode="trackcom"/>
    <body name="base_link" childclass="gen3">
      <inertial pos="-0.000648 -0.000166 0.084487" quat="0.999294 0.00139618 -0.0118387 0.035636" mass="1.697"
        diaginertia="0.00462407 0.00449437 0.00207755"/>
      <geom type="cylinder" size="0.05 0.075" pos="0 0 0.075" rgba="0.2 0.2 0.2 1"/>
      <body name="shoulder_link" pos="0 0 0.15643" quat="0 1 0 0">
        <inertial pos="-2.3e-05 -0.010364 -0.07336" quat="0.707051 0.0451246 -0.0453544 0.704263" mass="1.3773"
          diaginertia="0.00488868 0.00457 0.00135132"/>
        <joint name="joint_1"/>
        <geom fromto="0 0 0 0 0.005375 -0.12838"/>
        <body name="half_arm_1_link" pos="0 0.005375 -0.12838" quat="1 1 0 0">
          <inertial pos="-4.4e-05 -0.09958 -0.013278" quat="0.482348 0.516286 -0.516862 0.483366" mass="1.1636"
            diaginertia="0.0113017 0.011088 0.00102532"/>
          <joint name="joint_2" range="-2.24 2.24"/>
          <geom fromto="0 0 0 0 -0.21038 -0.006375"/>
          <body name="half_arm_2_link" pos="0 -0.21038 -0.006375" quat="1 -1 0 0">
            <inertial pos="-4.4e-05 -0.006641 -0.117892" quat="0.706144 0.0213722 -0.0209128 0.707437" mass="1.1636"
              diaginertia="0.0111633 0.010932 0.00100671"/>
            <joint name="joint_3"/>
            <geom fromto="0 0 0 0 0.006375 -0.21038"/>
            <body name="forearm_link" pos="0 0.006375 -0.21038" quat="1 1 0 0">
              <inertial pos="-1.8e-05 -0.075478 -0.015006" quat="0.483678 0.515961 -0.515859 0.483455" mass="0.9302"
                diaginertia="0.00834839 0.008147 0.000598606"/>
              <joint name="joint_4" range="-2.57 2.57"/>
              <geom fromto="0 0 0 0 -0.20843 -0.006375" size="0.04"/>
              <body name="spherical_wrist_1_link" pos="0 -0.20843 -0.006375" quat="1 -1 0 0" childclass="small_actuator">
                <inertial pos="1e-06 -0.009432 -0.063883" quat="0.703558 0.0707492 -0.0707492 0.703558" mass="0.6781"
                  diaginertia="0.00165901 0.001596 0.000346988"/>
                <joint name="joint_5"/>
                <geom fromto="0 0 0 0 0.00017505 -0.10593"/>
                <body name="spherical_wrist_2_link" pos="0 0.00017505 -0.10593" quat="1 1 0 0">
                  <inertial pos="1e-06 -0.045483 -0.00965" quat="0.44426 0.550121 -0.550121 0.44426" mass="0.6781"
                    diaginertia="0.00170087 0.001641 0.00035013"/>
                  <joint name="joint_6" range="-2.09 2.09"/>
                  <geom fromto="0 0 0 0 -0.10593 -0.00017505"/>
                  <body name="bracelet_link" pos="0 -0.10593 -0.00017505" quat="1 -1 0 0">
                    <inertial pos="0.000281 0.011402 -0.029798" quat="0.394358 0.596779 -0.577293 0.393789" mass="0.5"
                      diaginertia="0.000657336 0.000587019 0.000320645"/>
                    <joint name="joint_7"/>
                    <geom fromto="0 0 0 0 0 -0.061525" rgba="0.2 0.2 0.2 1"/>
                    <site name="pinch_site" pos="0 0 -0.061525" quat="0 1 0 0" size="0.01"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor class="large_actuator" name="joint_1" joint="joint_1"/>
    <motor class="large_actuator" name="joint_2" joint="joint_2"/>
    <motor class="large_actuator" name="joint_3" joint="joint_3"/>
    <motor class="large_actuator" name="joint_4" joint="joint_4"/>
    <motor class="small_actuator" name="joint_5" joint="joint_5"/>
    <motor class="small_actuator" name="joint_6" joint="joint_6"/>
    <motor class="small_actuator" name="joint_7" joint="joint_7"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0.26179939 3.14159265 -2.26892803 0 0.95993109 1.57079633"/>
    <key name="retract" qpos="0 -0.34906585 3.14159265 -2.54818071 0 -0.87266463 1.57079633"/>
  </keyframe>
</mujoco>
