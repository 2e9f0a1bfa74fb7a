<!-- Diagnosis variant (configs/suites/tblock-diagnosis.toml): the shipped T-block (tblock.xml) at the
     prism's mass, 0.15 kg (0.075 kg in the bar, 0.075 kg in the stem), to measure whether the
     T-block's extra third of mass (0.2 kg against 0.15 kg) is part of its gap to the paper. -->
<mujoco>
  <worldbody>
    <body name="object" pos="0.56784 -0.0254 0.04">
      <freejoint name="object"/>
      <geom name="object_bar" type="box" pos="0 0.045 0" size="0.12 0.03 0.04" mass="0.075" priority="1"
            friction="0.6 0.005 0.0001" contype="1" conaffinity="3" rgba="0.3 0.75 0.3 1"/>
      <geom name="object_stem" type="box" pos="0 -0.06 0" size="0.03 0.075 0.04" mass="0.075" priority="1"
            friction="0.6 0.005 0.0001" contype="1" conaffinity="3" rgba="0.3 0.75 0.3 1"/>
    </body>
  </worldbody>
</mujoco>
