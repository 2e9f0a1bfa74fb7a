<!-- T-block: unseen asymmetric object made of two boxes. The bar (0.24 x 0.06 m) carries 0.1 kg,
     the stem (0.06 x 0.15 m) 0.1 kg, so the centre of mass sits off the bar's centre, toward the stem. -->
<mujoco>
  <worldbody>
    <body name="object" pos="0.56784 -0.0254 0.04">
      <freejoint name="object"/>
      <geom name="object_bar" type="box" pos="0 0.045 0" size="0.12 0.03 0.04" mass="0.1" priority="1"
            friction="0.6 0.005 0.0001" contype="1" conaffinity="3" rgba="0.3 0.75 0.3 1"/>
      <geom name="object_stem" type="box" pos="0 -0.06 0" size="0.03 0.075 0.04" mass="0.1" priority="1"
            friction="0.6 0.005 0.0001" contype="1" conaffinity="3" rgba="0.3 0.75 0.3 1"/>
    </body>
  </worldbody>
</mujoco>
