<?xml version="1.0"?>
<!-- Test URDF of dsec-replay: a fixed root and one revolute link carrying Panda's link4
     collision mesh by a path relative to this file (see SOURCES.md). -->
<robot name="tiny_link4">
  <link name="root"/>
  <joint name="j1" type="revolute">
    <parent link="root"/>
    <child link="arm"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="10" velocity="2"/>
  </joint>
  <link name="arm">
    <inertial>
      <mass value="1.0"/>
      <inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <collision>
      <origin xyz="0.05 0 0" rpy="0 0 0.3"/>
      <geometry><mesh filename="panda_link4.stl"/></geometry>
    </collision>
  </link>
  <joint name="tool_joint" type="fixed">
    <parent link="arm"/>
    <child link="tool"/>
    <origin xyz="0.3 0 0"/>
  </joint>
  <link name="tool"/>
</robot>
