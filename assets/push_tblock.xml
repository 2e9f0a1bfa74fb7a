<!-- Franka push scene with the tblock object. -->
<mujoco model="franka_push_tblock">
  <include file="push_base.xml"/>
  <include file="objects/tblock.xml"/>
</mujoco>
