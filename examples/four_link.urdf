<?xml version="1.0"?>
<robot name="four_link">
  <link name="base_link"/>
  <link name="link1">
    <inertial>
      <origin xyz="0.125 0 0" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.015625" ixy="0" ixz="0" iyy="0.015625" iyz="0" izz="0.015625"/>
    </inertial>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.0471975511965976" upper="1.0471975511965976" effort="1000" velocity="100"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.006666666666666668" ixy="0" ixz="0" iyy="0.006666666666666668" iyz="0" izz="0.006666666666666668"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.25 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.0471975511965976" upper="1.0471975511965976" effort="1000" velocity="100"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0.075 0 0" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.0028124999999999995" ixy="0" ixz="0" iyy="0.0028124999999999995" iyz="0" izz="0.0028124999999999995"/>
    </inertial>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.0471975511965976" upper="1.0471975511965976" effort="1000" velocity="100"/>
  </joint>
  <link name="link4">
    <inertial>
      <origin xyz="0.05 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0008333333333333335" ixy="0" ixz="0" iyy="0.0008333333333333335" iyz="0" izz="0.0008333333333333335"/>
    </inertial>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.15 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.0471975511965976" upper="1.0471975511965976" effort="1000" velocity="100"/>
  </joint>
  <link name="hand"/>
  <joint name="hand_joint" type="fixed">
    <parent link="link4"/>
    <child link="hand"/>
    <origin xyz="0.1 0 0" rpy="0 0 0"/>
  </joint>
</robot>
