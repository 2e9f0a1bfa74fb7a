<!-- Cube: unseen symmetric object (half-size 0.05 m, 0.15 kg, friction 0.6). -->
<mujoco>
  <worldbody>
    <body name="object" pos="0.56784 -0.0254 0.05">
      <freejoint name="object"/>
      <geom name="object" type="box" size="0.05 0.05 0.05" mass="0.15" priority="1"
            friction="0.6 0.005 0.0001" contype="1" conaffinity="3" rgba="0.2 0.5 0.85 1"/>
    </body>
  </worldbody>
</mujoco>
