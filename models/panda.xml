<!--
  A 7-joint arm: the Franka Emika Panda of MuJoCo Menagerie (franka_emika_panda/panda_nohand.xml,
  Apache License 2.0, see models/LICENSE.panda), adapted for iclsafe:

  - every mesh replaced by a primitive capsule or sphere (drawing only: contacts are disabled);
    the inertials (mass, centre of mass, full inertia) are the shipped ones, unchanged;
  - the position-controlled <general> actuators replaced by torque motors with the Panda's
    torque limits (87 N m on joints 1-4, 12 N m on joints 5-7) as ctrlrange;
  - the integrator set to Euler (the method's data equation and rows are exact for MuJoCo's Euler
    step); the 2 ms step, the joint armature (0.1 kg m^2) and damping (1 N m s/rad) and the joint
    ranges are as shipped;
  - a site "hand" at the shipped attachment site, and the keyframe "home" kept.
-->
<mujoco model="panda">
  <compiler angle="radian" autolimits="true"/>

  <option integrator="Euler" timestep="0.002">
    <flag contact="disable"/>
  </option>

  <default>
    <default class="panda">
      <joint armature="0.1" damping="1" axis="0 0 1" range="-2.8973 2.8973"/>
      <geom type="capsule" size="0.055" contype="0" conaffinity="0" rgba="0.92 0.93 0.93 1"/>
      <motor ctrlrange="-87 87"/>
      <default class="wrist">
        <motor ctrlrange="-12 12"/>
      </default>
    </default>
  </default>

  <worldbody>
    <light name="top" pos="0 0 2" mode="trackcom"/>
    <body name="link0" childclass="panda">
      <inertial mass="0.629769" pos="-0.041018 -0.00014 0.049974"
          fullinertia="0.00315 0.00388 0.004285 8.2904e-7 0.00015 8.2299e-6"/>
      <geom type="cylinder" size="0.09 0.07" pos="-0.03 0 0.07" rgba="0.25 0.25 0.25 1"/>
      <body name="link1" pos="0 0 0.333">
        <inertial mass="4.970684" pos="0.003875 0.002081 -0.04762"
            fullinertia="0.70337 0.70661 0.0091170 -0.00013900 0.0067720 0.019169"/>
        <joint name="joint1"/>
        <geom fromto="0 0 -0.19 0 0 0"/>
        <body name="link2" quat="1 -1 0 0">
          <inertial mass="0.646926" pos="-0.003141 -0.02872 0.003495"
              fullinertia="0.0079620 2.8110e-2 2.5995e-2 -3.925e-3 1.0254e-2 7.04e-4"/>
          <joint name="joint2" range="-1.7628 1.7628"/>
          <geom fromto="0 0 0 0 -0.316 0"/>
          <body name="link3" pos="0 -0.316 0" quat="1 1 0 0">
            <joint name="joint3"/>
            <inertial mass="3.228604" pos="2.7518e-2 3.9252e-2 -6.6502e-2"
                fullinertia="3.7242e-2 3.6155e-2 1.083e-2 -4.761e-3 -1.1396e-2 -1.2805e-2"/>
            <geom fromto="0 0 -0.1 0.0825 0 0" size="0.05"/>
            <body name="link4" pos="0.0825 0 0" quat="1 1 0 0">
              <inertial mass="3.587895" pos="-5.317e-2 1.04419e-1 2.7454e-2"
                  fullinertia="2.5853e-2 1.9552e-2 2.8323e-2 7.796e-3 -1.332e-3 8.641e-3"/>
              <joint name="joint4" range="-3.0718 -0.0698"/>
              <geom fromto="0 0 0 -0.0825 0.384 0" size="0.05"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="1 -1 0 0">
                <inertial mass="1.225946" pos="-1.1953e-2 4.1065e-2 -3.8437e-2"
                    fullinertia="3.5549e-2 2.9474e-2 8.627e-3 -2.117e-3 -4.037e-3 2.29e-4"/>
                <joint name="joint5"/>
                <geom fromto="0 0 -0.12 0 0 0" size="0.045"/>
                <body name="link6" quat="1 1 0 0">
                  <inertial mass="1.666555" pos="6.0149e-2 -1.4117e-2 -1.0517e-2"
                      fullinertia="1.964e-3 4.354e-3 5.433e-3 1.09e-4 -1.158e-3 3.41e-4"/>
                  <joint name="joint6" range="-0.0175 3.7525"/>
                  <geom fromto="0 0 0 0.088 0 0" size="0.045"/>
                  <body name="link7" pos="0.088 0 0" quat="1 1 0 0">
                    <inertial mass="7.35522e-01" pos="1.0517e-2 -4.252e-3 6.1597e-2"
                        fullinertia="1.2516e-2 1.0027e-2 4.815e-3 -4.28e-4 -1.196e-3 -7.41e-4"/>
                    <joint name="joint7"/>
                    <geom fromto="0 0 0 0 0 0.107" size="0.04" rgba="0.25 0.25 0.25 1"/>
                    <site name="hand" pos="0 0 0.107" quat="0.3826834 0 0 0.9238795" size="0.01"/>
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
    <motor class="panda" name="joint1" joint="joint1"/>
    <motor class="panda" name="joint2" joint="joint2"/>
    <motor class="panda" name="joint3" joint="joint3"/>
    <motor class="panda" name="joint4" joint="joint4"/>
    <motor class="wrist" name="joint5" joint="joint5"/>
    <motor class="wrist" name="joint6" joint="joint6"/>
    <motor class="wrist" name="joint7" joint="joint7"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0 0 -1.57079 0 1.57079 -0.7853"/>
  </keyframe>
</mujoco>
