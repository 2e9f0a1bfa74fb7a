<!-- Rectangular prism: the nominal training object (MuJoCo Playground's box: half-sizes
     0.07553 x 0.11482 x 0.05073 m, 0.15 kg, friction 0.6). One free body named "object". -->
<mujoco>
  <worldbody>
    <body name="object" pos="0.56784 -0.0254 0.05073">
      <freejoint name="object"/>
      <geom name="object" type="box" size="0.07553 0.11482 0.05073" mass="0.15" priority="1"
            friction="0.6 0.005 0.0001" contype="1" conaffinity="3" rgba="0.85 0.45 0.1 1"/>
    </body>
  </worldbody>
</mujoco>
