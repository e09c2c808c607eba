<?xml version="1.0"?>
<robot name="three_dof_robot">
  <link name="link1">
    <inertial>
      <mass value="1"/>
      <inertia ixx="0.0325" ixy="0.0" ixz="0.0" iyy="0.0325" iyz="0.0" izz="0.005"/>
      <origin xyz="0 0 0.3"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.3" rpy="0 0 0"/>
      <geometry>
        <cylinder length="0.6" radius="0.1"/>
      </geometry>
      <material name="Cyan">
        <color rgba="0 1.0 1.0 1.0"/>
      </material>
    </visual>
    <collision>
      <geometry>
        <cylinder length="0.6" radius="0.1"/>
      </geometry>
      <origin xyz="0 0 0.3"/>
    </collision>
  </link>
  <link name="link2">
    <inertial>
      <mass value="1"/>
      <inertia ixx="0.0325" ixy="0.0" ixz="0.0" iyy="0.0325" iyz="0.0" izz="0.005"/>
      <origin xyz="0 0 0.3"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.3" rpy="0 0 0"/>
      <geometry>
        <cylinder length="0.6" radius="0.1"/>
      </geometry>
      <material name="Cyan">
        <color rgba="0 1.0 1.0 1.0"/>
      </material>
    </visual>
    <collision>
      <geometry>
        <cylinder length="0.6" radius="0.1"/>
      </geometry>
      <origin xyz="0 0 0.3"/>
    </collision>
  </link>
  <link name="link3">
    <inertial>
      <mass value="1"/>
      <inertia ixx="0.0325" ixy="0.0" ixz="0.0" iyy="0.0325" iyz="0.0" izz="0.005"/>
      <origin xyz="0 0 0.3"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.3" rpy="0 0 0"/>
      <geometry>
        <cylinder length="0.6" radius="0.1"/>
      </geometry>
      <material name="Cyan">
        <color rgba="0 1.0 1.0 1.0"/>
      </material>
    </visual>
    <collision>
      <geometry>
        <cylinder length="0.6" radius="0.1"/>
      </geometry>
      <origin xyz="0 0 0.3"/>
    </collision>
  </link>
  <link name="link4">
    <inertial>
      <mass value="1"/>
      <inertia ixx="0.0325" ixy="0.0" ixz="0.0" iyy="0.0325" iyz="0.0" izz="0.005"/>
      <origin xyz="0 0 0.3"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.3" rpy="0 0 0"/>
      <geometry>
        <cylinder length="0.6" radius="0.1"/>
      </geometry>
      <material name="Cyan">
        <color rgba="0 1.0 1.0 1.0"/>
      </material>
    </visual>
    <collision>
      <geometry>
        <cylinder length="0.6" radius="0.1"/>
      </geometry>
      <origin xyz="0 0 0.3"/>
    </collision>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0.6" rpy="0 0 0"/>
    <limit effort="30" velocity="1.0" lower="-1.5708" upper="1.5708"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0 0 0.6" rpy="0 0 0"/>
    <limit effort="30" velocity="1.0" lower="-1.5708" upper="1.5708"/>
  </joint>
  <joint name="joint3" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0 0 0.6" rpy="0 0 0"/>
    <limit effort="30" velocity="1.0" lower="-1.5708" upper="1.5708"/>
  </joint>
  <transmission name="joint1_transmission" type="SimpleTransmission">
    <joint name="joint1"/>
    <actuator name="joint1"/>
  </transmission>
  <transmission name="joint2_transmission" type="SimpleTransmission">
    <joint name="joint2"/>
    <actuator name="joint2"/>
  </transmission>
  <transmission name="joint3_transmission" type="SimpleTransmission">
    <joint name="joint3"/>
    <actuator name="joint3"/>
  </transmission>
</robot>
