<!-- Franka push scene with the prism object. -->
<mujoco model="franka_push_prism">
  <include file="push_base.xml"/>
  <include file="objects/prism.xml"/>
</mujoco>
