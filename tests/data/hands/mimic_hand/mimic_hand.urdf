<?xml version="1.0"?>
<!-- A three-finger hand in the style of the dex-urdf hands (e.g. inspire_hand): mesh paths relative to
     this file, intermediate joints that <mimic> the proximal ones, fixed tip links (written for the
     tests; the numbers are not a real hand's). -->
<robot name="mimic_hand">
  <link name="hand_base_link">
    <inertial><origin xyz="0 0 0.01"/><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
    <visual><origin xyz="0 0 0"/><geometry><mesh filename="meshes/visual/palm.stl"/></geometry></visual>
    <collision><origin xyz="0 0 0.05"/><geometry><box size="0.04 0.08 0.1"/></geometry></collision>
  </link>
  <link name="index_proximal">
    <inertial><origin xyz="0 0 0.01"/><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
    <collision><origin xyz="0 0 0.015"/><geometry><box size="0.016 0.016 0.03"/></geometry></collision>
  </link>
  <link name="index_intermediate">
    <inertial><origin xyz="0 0 0.01"/><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
    <collision><origin xyz="0 0 0.0125"/><geometry><box size="0.014 0.014 0.025"/></geometry></collision>
  </link>
  <link name="index_tip">
    <inertial><origin xyz="0 0 0.01"/><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
    <collision><origin xyz="0 0 0"/><geometry><sphere radius="0.009"/></geometry></collision>
  </link>
  <joint name="index_proximal_joint" type="revolute">
    <origin xyz="0 0.02 0.1" rpy="0 0 0"/>
    <parent link="hand_base_link"/>
    <child link="index_proximal"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="1.7" effort="1" velocity="1"/>
  </joint>
  <joint name="index_intermediate_joint" type="revolute">
    <origin xyz="0 0 0.032" rpy="0 0 0"/>
    <parent link="index_proximal"/>
    <child link="index_intermediate"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="1.8" effort="1" velocity="1"/>
    <mimic joint="index_proximal_joint" multiplier="1.06" offset="-0.04"/>
  </joint>
  <joint name="index_tip_joint" type="fixed">
    <origin xyz="0 -0.004 0.03" rpy="0 0 0"/>
    <parent link="index_intermediate"/>
    <child link="index_tip"/>
  </joint>
  <link name="middle_proximal">
    <inertial><origin xyz="0 0 0.01"/><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
    <collision><origin xyz="0 0 0.015"/><geometry><box size="0.016 0.016 0.03"/></geometry></collision>
  </link>
  <link name="middle_intermediate">
    <inertial><origin xyz="0 0 0.01"/><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
    <collision><origin xyz="0 0 0.0125"/><geometry><box size="0.014 0.014 0.025"/></geometry></collision>
  </link>
  <link name="middle_tip">
    <inertial><origin xyz="0 0 0.01"/><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
    <collision><origin xyz="0 0 0"/><geometry><sphere radius="0.009"/></geometry></collision>
  </link>
  <joint name="middle_proximal_joint" type="revolute">
    <origin xyz="0 -0.0 0.1" rpy="0 0 0"/>
    <parent link="hand_base_link"/>
    <child link="middle_proximal"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="1.7" effort="1" velocity="1"/>
  </joint>
  <joint name="middle_intermediate_joint" type="revolute">
    <origin xyz="0 0 0.032" rpy="0 0 0"/>
    <parent link="middle_proximal"/>
    <child link="middle_intermediate"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="1.8" effort="1" velocity="1"/>
    <mimic joint="middle_proximal_joint" multiplier="1.06" offset="-0.04"/>
  </joint>
  <joint name="middle_tip_joint" type="fixed">
    <origin xyz="0 -0.004 0.03" rpy="0 0 0"/>
    <parent link="middle_intermediate"/>
    <child link="middle_tip"/>
  </joint>
  <link name="thumb_proximal_base">
    <inertial><origin xyz="0 0 0.01"/><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
    <collision><origin xyz="0 0 0.0"/><geometry><box size="0.02 0.02 0.02"/></geometry></collision>
  </link>
  <link name="thumb_proximal">
    <inertial><origin xyz="0 0 0.01"/><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
    <collision><origin xyz="0 0 0.015"/><geometry><box size="0.016 0.016 0.03"/></geometry></collision>
  </link>
  <link name="thumb_intermediate">
    <inertial><origin xyz="0 0 0.01"/><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
    <collision><origin xyz="0 0 0.01"/><geometry><box size="0.014 0.014 0.02"/></geometry></collision>
  </link>
  <link name="thumb_distal">
    <inertial><origin xyz="0 0 0.01"/><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
    <collision><origin xyz="0 0 0.01"/><geometry><box size="0.014 0.014 0.02"/></geometry></collision>
  </link>
  <link name="thumb_tip">
    <inertial><origin xyz="0 0 0.01"/><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
    <collision><origin xyz="0 0 0"/><geometry><mesh filename="meshes/collision/white_tip.obj"/></geometry></collision>
  </link>
  <joint name="thumb_proximal_yaw_joint" type="revolute">
    <origin xyz="0.02 0.03 0.04" rpy="0 0.3 0"/>
    <parent link="hand_base_link"/>
    <child link="thumb_proximal_base"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.1" upper="1.3" effort="1" velocity="1"/>
  </joint>
  <joint name="thumb_proximal_pitch_joint" type="revolute">
    <origin xyz="0.0 0.0 0.01" rpy="0 0 0"/>
    <parent link="thumb_proximal_base"/>
    <child link="thumb_proximal"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.5" effort="1" velocity="1"/>
  </joint>
  <joint name="thumb_intermediate_joint" type="revolute">
    <origin xyz="0 0 0.032" rpy="0 0 0"/>
    <parent link="thumb_proximal"/>
    <child link="thumb_intermediate"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.8" effort="1" velocity="1"/>
    <mimic joint="thumb_proximal_pitch_joint" multiplier="1.6" offset="0.0"/>
  </joint>
  <joint name="thumb_distal_joint" type="revolute">
    <origin xyz="0 0 0.022" rpy="0 0 0"/>
    <parent link="thumb_intermediate"/>
    <child link="thumb_distal"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="1.2" effort="1" velocity="1"/>
    <mimic joint="thumb_proximal_pitch_joint" multiplier="2.4" offset="0.0"/>
  </joint>
  <joint name="thumb_tip_joint" type="fixed">
    <origin xyz="0 0 0.024" rpy="0 0 0"/>
    <parent link="thumb_distal"/>
    <child link="thumb_tip"/>
  </joint>
</robot>
