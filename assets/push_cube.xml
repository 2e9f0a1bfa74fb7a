<!-- Franka push scene with the cube object. -->
<mujoco model="franka_push_cube">
  <include file="push_base.xml"/>
  <include file="objects/cube.xml"/>
</mujoco>
