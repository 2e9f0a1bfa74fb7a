<!--
  Franka Emika Panda with a closed Robotiq 2F-85 (rigid primitives) on a floor, with the far wall
  and the mocap target ghost: everything of the push scene except the object.
  Written for pgcem from the public figures in shared/reference/franka-push-facts.md (sections 1-3).
  Included by the push_*.xml scenes; objects come from objects/*.xml.

  Collision filtering: arm and gripper geoms have contype 2 / conaffinity 1, so the arm never collides
  with itself; floor, wall and objects have contype 1 / conaffinity 3, so they collide with the arm and
  with each other.
-->
<mujoco>
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="Euler" cone="pyramidal"/>
  <size nconmax="100" njmax="500" nstack="60000"/>

  <default>
    <default class="panda">
      <joint axis="0 0 1" armature="0.1" damping="1"/>
      <geom type="capsule" contype="2" conaffinity="1" group="3" rgba="0.95 0.95 0.95 1"/>
    </default>
    <default class="finger">
      <geom contype="2" conaffinity="1" solimp="0.99 0.995 0.01" solref="0.01 1"
            friction="1 0.005 0.0001" rgba="0.2 0.2 0.2 1"/>
    </default>
    <default class="scenery">
      <geom contype="1" conaffinity="3"/>
    </default>
  </default>

  <visual>
    <global offwidth="1280" offheight="720"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.3 0.35" rgb2="0.3 0.35 0.4" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0.1"/>
  </asset>

  <worldbody>
    <light pos="0.5 0 2" dir="0 0 -1" directional="true"/>
    <!-- Floor doubles as the table top (z = 0); its friction is below every object's so that
         objects carry priority and their own (scaled) friction governs the sliding contact. -->
    <geom name="floor" class="scenery" type="plane" size="2 2 0.05" material="grid" friction="0.3 0.005 0.0001"/>
    <geom name="far_wall" class="scenery" type="box" pos="1.05 0 0.15" size="0.025 1.0 0.15" rgba="0.6 0.55 0.5 1"/>

    <!-- Target pose ghost: visual only, moved by the task through mocap_pos/mocap_quat. -->
    <body name="target" mocap="true" pos="0.568 -0.025 0.05">
      <geom name="target_x" type="box" size="0.06 0.004 0.004" pos="0.06 0 0" contype="0" conaffinity="0" rgba="0.9 0.2 0.2 0.5"/>
      <geom name="target_y" type="box" size="0.004 0.06 0.004" pos="0 0.06 0" contype="0" conaffinity="0" rgba="0.2 0.9 0.2 0.5"/>
      <geom name="target_z" type="box" size="0.004 0.004 0.03" pos="0 0 0.03" contype="0" conaffinity="0" rgba="0.2 0.2 0.9 0.5"/>
    </body>

    <body name="link0" childclass="panda">
      <inertial mass="0.629769" pos="-0.041018 -0.00014 0.049974"
                fullinertia="0.00315 0.00388 0.004285 8.2904e-7 0.00015 8.2299e-6"/>
      <geom fromto="-0.09 0 0.06 -0.06 0 0.06" size="0.06"/>
      <body name="link1" pos="0 0 0.333">
        <inertial mass="4.970684" pos="0.003875 0.002081 -0.04762"
                  fullinertia="0.70337 0.70661 0.009117 -0.000139 0.006772 0.019169"/>
        <joint name="joint1" range="-2.8973 2.8973"/>
        <geom fromto="0 0 -0.27 0 0 -0.05" size="0.06"/>
        <body name="link2" quat="1 -1 0 0">
          <inertial mass="0.646926" pos="-0.003141 -0.02872 0.003495"
                    fullinertia="0.007962 0.02811 0.025995 -0.003925 0.010254 0.000704"/>
          <joint name="joint2" range="-1.7628 1.7628"/>
          <geom fromto="0 0 -0.06 0 0 0.06" size="0.06"/>
          <body name="link3" pos="0 -0.316 0" quat="1 1 0 0">
            <inertial mass="3.228604" pos="0.027518 0.039252 -0.066502"
                      fullinertia="0.037242 0.036155 0.01083 -0.004761 -0.011396 -0.012805"/>
            <joint name="joint3" range="-2.8973 2.8973"/>
            <geom fromto="0 0 -0.22 0 0 -0.07" size="0.06"/>
            <body name="link4" pos="0.0825 0 0" quat="1 1 0 0">
              <inertial mass="3.587895" pos="-0.05317 0.104419 0.027454"
                        fullinertia="0.025853 0.019552 0.028323 0.007796 -0.001332 0.008641"/>
              <joint name="joint4" range="-3.0718 -0.0698"/>
              <geom fromto="0 0 -0.06 0 0 0.06" size="0.06"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="1 -1 0 0">
                <inertial mass="1.225946" pos="-0.011953 0.041065 -0.038437"
                          fullinertia="0.035549 0.029474 0.008627 -0.002117 -0.004037 0.000229"/>
                <joint name="joint5" range="-2.8973 2.8973"/>
                <geom fromto="0 0 -0.31 0 0 -0.21" size="0.06"/>
                <geom fromto="0 0.08 -0.20 0 0.08 -0.06" size="0.025"/>
                <body name="link6" quat="1 1 0 0">
                  <inertial mass="1.666555" pos="0.060149 -0.014117 -0.010517"
                            fullinertia="0.001964 0.004354 0.005433 0.000109 -0.001158 0.000341"/>
                  <joint name="joint6" range="-0.0175 3.7525"/>
                  <geom fromto="0 0 -0.07 0 0 0.01" size="0.05"/>
                  <body name="link7" pos="0.088 0 0" quat="1 1 0 0">
                    <inertial mass="0.735522" pos="0.010517 -0.004252 0.061597"
                              fullinertia="0.012516 0.010027 0.004815 -0.000428 -0.001196 -0.000741"/>
                    <joint name="joint7" range="-2.8973 2.8973"/>
                    <geom fromto="0 0 -0.06 0 0 0.08" size="0.04"/>
                    <site name="flange" pos="0 0 0.107" size="0.005"/>
                    <!-- Robotiq 2F-85, closed, on a 0.011 m coupling above the flange. -->
                    <body name="gripper" pos="0 0 0.118">
                      <inertial mass="0.925" pos="0 0 0.06" diaginertia="0.00148 0.00148 0.00074"/>
                      <geom name="housing" class="finger" type="capsule" fromto="0 0 0 0 0 0.09" size="0.04" rgba="0.1 0.1 0.1 1"/>
                      <geom name="coupler_l" class="finger" type="capsule" size="0.009"
                            fromto="0 0.02718 0.1213 0 0.05362 0.0913"/>
                      <geom name="coupler_r" class="finger" type="capsule" size="0.009"
                            fromto="0 -0.02718 0.1213 0 -0.05362 0.0913"/>
                      <geom name="follower_l" class="finger" type="capsule" size="0.009"
                            fromto="0 0.0111 0.115 0 0.0111 0.139"/>
                      <geom name="follower_r" class="finger" type="capsule" size="0.009"
                            fromto="0 -0.0111 0.115 0 -0.0111 0.139"/>
                      <geom name="pads" class="finger" type="box" pos="0 0 0.154" size="0.011 0.0081 0.01875"/>
                      <site name="grip" pos="0 0 0.145" size="0.008" rgba="1 0.5 0 1"/>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="world" body2="link0"/>
    <exclude body1="world" body2="link1"/>
  </contact>

  <!-- Joint torque motors, ctrl in N m (the task maps normalised actions to torque). -->
  <actuator>
    <motor name="joint1" joint="joint1" ctrlrange="-87 87"/>
    <motor name="joint2" joint="joint2" ctrlrange="-87 87"/>
    <motor name="joint3" joint="joint3" ctrlrange="-87 87"/>
    <motor name="joint4" joint="joint4" ctrlrange="-87 87"/>
    <motor name="joint5" joint="joint5" ctrlrange="-12 12"/>
    <motor name="joint6" joint="joint6" ctrlrange="-12 12"/>
    <motor name="joint7" joint="joint7" ctrlrange="-12 12"/>
  </actuator>

</mujoco>
