<!-- Test hand in the style of a MuJoCo Menagerie scene: the hand comes in through <include>. -->
<mujoco model="capsule_hand scene">
  <include file="right_hand.xml"/>

  <statistic center="0 0 0.1" extent="0.3"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
  </visual>

  <worldbody>
    <light pos="0 0 1"/>
    <geom name="floor" size="0 0 0.05" type="plane"/>
  </worldbody>
</mujoco>
