<!-- Scene in the style of a MuJoCo Menagerie scene.xml: the hand comes in through <include>. -->
<mujoco model="dlr_hand scene">
  <include file="dlr_hand.xml"/>
  <visual><headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3"/></visual>
  <worldbody>
    <light pos="0 0 1.5" dir="0 0 -1"/>
    <geom name="floor" size="0 0 0.05" type="plane"/>
  </worldbody>
</mujoco>
