<?xml version="1.0"?>
<!-- The built-in DLR-Hand-II-like hand (kincontact.chain.dlr_hand_ii().to_urdf()) with meshes in the
     style of the dex-urdf hands: paths relative to this file; flex3 <mimic>s flex2. For the tests. -->
<robot name="dlr_hand">
  <link name="palm">
    <visual><origin xyz="0 0 -0.006" rpy="0 0 0"/><geometry><mesh filename="meshes/visual/palm.stl"/></geometry></visual>
    <collision><origin xyz="0 0 -0.006" rpy="0 0 0"/><geometry><mesh filename="meshes/collision/palm.obj"/></geometry></collision>
  </link>
  <link name="thumb_base_link"/>
  <joint name="thumb_base" type="fixed">
    <parent link="palm"/>
    <child link="thumb_base_link"/>
    <origin xyz="0 -0.045 0" rpy="0 -1.5707963267948966 1.5707963267948966"/>
  </joint>
  <link name="thumb_abd_link">
    <inertial><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
  </link>
  <joint name="thumb_abd" type="revolute">
    <parent link="thumb_base_link"/>
    <child link="thumb_abd_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1.0 0 0"/>
    <limit lower="-0.75" upper="0.75" effort="10" velocity="10"/>
  </joint>
  <link name="thumb_flex1_link">
    <inertial><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
  </link>
  <joint name="thumb_flex1" type="revolute">
    <parent link="thumb_abd_link"/>
    <child link="thumb_flex1_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1.0 0"/>
    <limit lower="-0.3" upper="2.0" effort="10" velocity="10"/>
  </joint>
  <link name="thumb_flex2_link">
    <inertial><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
  </link>
  <joint name="thumb_flex2" type="revolute">
    <parent link="thumb_flex1_link"/>
    <child link="thumb_flex2_link"/>
    <origin xyz="0 0 0.055" rpy="0 0 0"/>
    <axis xyz="0 1.0 0"/>
    <limit lower="0" upper="1.9" effort="10" velocity="10"/>
  </joint>
  <link name="thumb_flex3_link">
    <inertial><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
  </link>
  <joint name="thumb_flex3" type="revolute">
    <parent link="thumb_flex2_link"/>
    <child link="thumb_flex3_link"/>
    <origin xyz="0 0 0.025" rpy="0 0 0"/>
    <axis xyz="0 1.0 0"/>
    <limit lower="0" upper="1.9" effort="10" velocity="10"/>
    <mimic joint="thumb_flex2" multiplier="1.0" offset="0"/>
  </joint>
  <link name="thumb_tip">
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.01"/></geometry></collision>
  </link>
  <joint name="thumb_tip_joint" type="fixed">
    <parent link="thumb_flex3_link"/>
    <child link="thumb_tip"/>
    <origin xyz="0 0 0.025" rpy="0 0 0"/>
  </joint>
  <link name="index_base_link"/>
  <joint name="index_base" type="fixed">
    <parent link="palm"/>
    <child link="index_base_link"/>
    <origin xyz="0.015 0.045 0" rpy="0 -1.5707963267948966 -1.5707963267948966"/>
  </joint>
  <link name="index_abd_link">
    <inertial><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
  </link>
  <joint name="index_abd" type="revolute">
    <parent link="index_base_link"/>
    <child link="index_abd_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1.0 0 0"/>
    <limit lower="-0.75" upper="0.75" effort="10" velocity="10"/>
  </joint>
  <link name="index_flex1_link">
    <inertial><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
  </link>
  <joint name="index_flex1" type="revolute">
    <parent link="index_abd_link"/>
    <child link="index_flex1_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1.0 0"/>
    <limit lower="-0.3" upper="2.0" effort="10" velocity="10"/>
  </joint>
  <link name="index_flex2_link">
    <inertial><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
  </link>
  <joint name="index_flex2" type="revolute">
    <parent link="index_flex1_link"/>
    <child link="index_flex2_link"/>
    <origin xyz="0 0 0.055" rpy="0 0 0"/>
    <axis xyz="0 1.0 0"/>
    <limit lower="0" upper="1.9" effort="10" velocity="10"/>
  </joint>
  <link name="index_flex3_link">
    <inertial><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
  </link>
  <joint name="index_flex3" type="revolute">
    <parent link="index_flex2_link"/>
    <child link="index_flex3_link"/>
    <origin xyz="0 0 0.025" rpy="0 0 0"/>
    <axis xyz="0 1.0 0"/>
    <limit lower="0" upper="1.9" effort="10" velocity="10"/>
    <mimic joint="index_flex2" multiplier="1.0" offset="0"/>
  </joint>
  <link name="index_tip">
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.01"/></geometry></collision>
  </link>
  <joint name="index_tip_joint" type="fixed">
    <parent link="index_flex3_link"/>
    <child link="index_tip"/>
    <origin xyz="0 0 0.025" rpy="0 0 0"/>
  </joint>
  <link name="middle_base_link"/>
  <joint name="middle_base" type="fixed">
    <parent link="palm"/>
    <child link="middle_base_link"/>
    <origin xyz="-0.015 0.045 0" rpy="0 -1.5707963267948966 -1.5707963267948966"/>
  </joint>
  <link name="middle_abd_link">
    <inertial><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
  </link>
  <joint name="middle_abd" type="revolute">
    <parent link="middle_base_link"/>
    <child link="middle_abd_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1.0 0 0"/>
    <limit lower="-0.75" upper="0.75" effort="10" velocity="10"/>
  </joint>
  <link name="middle_flex1_link">
    <inertial><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
  </link>
  <joint name="middle_flex1" type="revolute">
    <parent link="middle_abd_link"/>
    <child link="middle_flex1_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1.0 0"/>
    <limit lower="-0.3" upper="2.0" effort="10" velocity="10"/>
  </joint>
  <link name="middle_flex2_link">
    <inertial><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
  </link>
  <joint name="middle_flex2" type="revolute">
    <parent link="middle_flex1_link"/>
    <child link="middle_flex2_link"/>
    <origin xyz="0 0 0.055" rpy="0 0 0"/>
    <axis xyz="0 1.0 0"/>
    <limit lower="0" upper="1.9" effort="10" velocity="10"/>
  </joint>
  <link name="middle_flex3_link">
    <inertial><mass value="0.01"/><inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/></inertial>
  </link>
  <joint name="middle_flex3" type="revolute">
    <parent link="middle_flex2_link"/>
    <child link="middle_flex3_link"/>
    <origin xyz="0 0 0.025" rpy="0 0 0"/>
    <axis xyz="0 1.0 0"/>
    <limit lower="0" upper="1.9" effort="10" velocity="10"/>
    <mimic joint="middle_flex2" multiplier="1.0" offset="0"/>
  </joint>
  <link name="middle_tip">
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.01"/></geometry></collision>
  </link>
  <joint name="middle_tip_joint" type="fixed">
    <parent link="middle_flex3_link"/>
    <child link="middle_tip"/>
    <origin xyz="0 0 0.025" rpy="0 0 0"/>
  </joint>
</robot>
