<!--
  A 7-joint arm: the Franka Emika Panda of MuJoCo Menagerie (franka_emika_panda/panda_nohand.xml,
  Apache License 2.0, see models/LICENSE.panda), as its maker ships it but for two changes:

  - every mesh replaced by one primitive per link (a cylinder for the base, capsules), and these
    collide as the shipped collision meshes do (contype and conaffinity 1; MuJoCo skips a body and
    its parent). The capsules stop short of the joints they would straddle: at the home pose no two
    geoms touch, and at 3000 random poses 0.05 rad inside the joint ranges neither do links 2 and 4,
    4 and 6 or 5 and 7 (the wrist's neighbours). Folded down, the wrist and the hand can reach the
    base and link1, as the real arm can: the panda scenario keeps link6's and link7's origins and the
    hand above its table and out of a keep-out capsule about the base's column
    (PandaConfig.guarded_bodies, column_radius). The inertials (mass, centre of mass, full
    inertia) are the shipped ones, unchanged;
  - integrator="implicitfast" where the maker ships "implicit": implicit's step also differentiates
    the Coriolis forces, which the method's declared form does not have (0.5% of a step's velocity
    change on this arm); implicitfast integrates the joints' damping and the servos' velocity gains
    implicitly and nothing else, which the form does exactly.

  Kept as shipped: the position servos (<general>, gain kp, affine bias -kp q - kv v) with their
  ctrlrange (the joint ranges) and forcerange (87 N m on joints 1-4, 12 N m on 5-7), the default
  2 ms step, the joint armature (0.1 kg m^2), damping (1 N m s/rad) and ranges, and the keyframe
  "home". The shipped site "attachment_site" is named "hand".
-->
<mujoco model="panda">
  <compiler angle="radian" autolimits="true"/>

  <option integrator="implicitfast"/>

  <default>
    <default class="panda">
      <joint armature="0.1" damping="1" axis="0 0 1" range="-2.8973 2.8973"/>
      <general dyntype="none" biastype="affine" ctrlrange="-2.8973 2.8973" forcerange="-87 87"/>
      <geom type="capsule" size="0.055" rgba="0.92 0.93 0.93 1"/>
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
        <geom fromto="0 0 -0.13 0 0 0"/>
        <body name="link2" quat="1 -1 0 0">
          <inertial mass="0.646926" pos="-0.003141 -0.02872 0.003495"
              fullinertia="0.0079620 2.8110e-2 2.5995e-2 -3.925e-3 1.0254e-2 7.04e-4"/>
          <joint name="joint2" range="-1.7628 1.7628"/>
          <geom fromto="0 0 0 0 -0.19 0"/>
          <body name="link3" pos="0 -0.316 0" quat="1 1 0 0">
            <joint name="joint3"/>
            <inertial mass="3.228604" pos="2.7518e-2 3.9252e-2 -6.6502e-2"
                fullinertia="3.7242e-2 3.6155e-2 1.083e-2 -4.761e-3 -1.1396e-2 -1.2805e-2"/>
            <geom fromto="0 0 -0.1 0.0825 0 0" size="0.05"/>
            <body name="link4" pos="0.0825 0 0" quat="1 1 0 0">
              <inertial mass="3.587895" pos="-5.317e-2 1.04419e-1 2.7454e-2"
                  fullinertia="2.5853e-2 1.9552e-2 2.8323e-2 7.796e-3 -1.332e-3 8.641e-3"/>
              <joint name="joint4" range="-3.0718 -0.0698"/>
              <geom fromto="0 0 0 -0.0825 0.2 0" size="0.05"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="1 -1 0 0">
                <inertial mass="1.225946" pos="-1.1953e-2 4.1065e-2 -3.8437e-2"
                    fullinertia="3.5549e-2 2.9474e-2 8.627e-3 -2.117e-3 -4.037e-3 2.29e-4"/>
                <joint name="joint5"/>
                <geom fromto="0 0 -0.15 0 0 -0.09" size="0.045"/>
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
    <general class="panda" name="actuator1" joint="joint1" gainprm="4500" biasprm="0 -4500 -450"/>
    <general class="panda" name="actuator2" joint="joint2" gainprm="4500" biasprm="0 -4500 -450"
        ctrlrange="-1.7628 1.7628"/>
    <general class="panda" name="actuator3" joint="joint3" gainprm="3500" biasprm="0 -3500 -350"/>
    <general class="panda" name="actuator4" joint="joint4" gainprm="3500" biasprm="0 -3500 -350"
        ctrlrange="-3.0718 -0.0698"/>
    <general class="panda" name="actuator5" joint="joint5" gainprm="2000" biasprm="0 -2000 -200"
        forcerange="-12 12"/>
    <general class="panda" name="actuator6" joint="joint6" gainprm="2000" biasprm="0 -2000 -200"
        forcerange="-12 12" ctrlrange="-0.0175 3.7525"/>
    <general class="panda" name="actuator7" joint="joint7" gainprm="2000" biasprm="0 -2000 -200"
        forcerange="-12 12"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0 0 -1.57079 0 1.57079 -0.7853"
        ctrl="0 0 0 -1.57079 0 1.57079 -0.7853"/>
  </keyframe>
</mujoco>
