<!--
  Planar Push-T for pgcem: a T-shaped block on a table, pushed to a target pose by a cylindrical
  pusher actuated in x-y. Written for pgcem from the public dimensions of the Diffusion Policy
  benchmark (a T of a 120 x 30 bar over a 30 x 90 stem, a round pusher of radius 15, in pixels;
  here 1 px = 1 mm) and the joint layout of hydrax's Push-T (slide x, slide y, hinge z).

  The table's friction acts as Coulomb friction (frictionloss) and viscous damping on the block's
  three planar joints, so the block moves only while pushed and no floor contact is needed; the
  pusher-block contact has its own sliding friction. Only pusher (contype 1) and block
  (conaffinity 1) collide.

  State: qpos = [block x, block y, block yaw, pusher x, pusher y]. Actions (normalised to [-1, 1])
  are pusher velocity targets, scaled by the task (worker/src/task/pusht/).
-->
<mujoco model="pusht">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="Euler" cone="pyramidal"/>
  <size nconmax="20" njmax="60"/>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.25 0.3 0.35" rgb2="0.3 0.35 0.4" width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="6 6" reflectance="0.1"/>
  </asset>

  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1" directional="true"/>
    <!-- The table top (z = 0), 0.6 m square; visual only. -->
    <geom name="table" type="plane" size="0.3 0.3 0.01" material="grid" contype="0" conaffinity="0"/>

    <!-- Target pose ghost: a flat outline of the T, moved by the task through mocap_pos/mocap_quat. -->
    <body name="target" mocap="true" pos="0 0 0.0005">
      <geom name="target_bar" type="box" size="0.06 0.015 0.0005" pos="0 0.045 0" contype="0" conaffinity="0" rgba="0.2 0.8 0.3 0.35"/>
      <geom name="target_stem" type="box" size="0.015 0.045 0.0005" pos="0 -0.015 0" contype="0" conaffinity="0" rgba="0.2 0.8 0.3 0.35"/>
    </body>

    <!-- The T block: bar on top (y in [0.03, 0.06]), stem below (y in [-0.06, 0.03]), 3 cm high. -->
    <body name="block" pos="0 0 0.015">
      <joint name="block_x" type="slide" axis="1 0 0" damping="0.5" frictionloss="0.4"/>
      <joint name="block_y" type="slide" axis="0 1 0" damping="0.5" frictionloss="0.4"/>
      <joint name="block_yaw" type="hinge" axis="0 0 1" damping="0.005" frictionloss="0.008"/>
      <geom name="block_bar" type="box" size="0.06 0.015 0.015" pos="0 0.045 0" density="800"
            contype="0" conaffinity="1" friction="0.5 0.005 0.0001" rgba="0.85 0.45 0.2 1"/>
      <geom name="block_stem" type="box" size="0.015 0.045 0.015" pos="0 -0.015 0" density="800"
            contype="0" conaffinity="1" friction="0.5 0.005 0.0001" rgba="0.85 0.45 0.2 1"/>
    </body>

    <!-- The pusher: a cylinder of radius 15 mm on two slide joints. -->
    <body name="pusher" pos="0 -0.15 0.015">
      <joint name="pusher_x" type="slide" axis="1 0 0" damping="0.1"/>
      <joint name="pusher_y" type="slide" axis="0 1 0" damping="0.1"/>
      <geom name="pusher" type="cylinder" size="0.015 0.015" mass="0.3"
            contype="1" conaffinity="0" friction="0.5 0.005 0.0001" rgba="0.3 0.4 0.9 1"/>
      <site name="tip" pos="0 0 0" size="0.005"/>
    </body>
  </worldbody>

  <actuator>
    <!-- Velocity servos: force = kv (target - velocity), target in [-0.25, 0.25] m/s. -->
    <velocity name="pusher_vx" joint="pusher_x" kv="15" ctrlrange="-0.25 0.25" forcerange="-10 10"/>
    <velocity name="pusher_vy" joint="pusher_y" kv="15" ctrlrange="-0.25 0.25" forcerange="-10 10"/>
  </actuator>
</mujoco>
