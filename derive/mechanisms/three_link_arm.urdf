<?xml version="1.0"?>
<!-- A three-joint arm of apfc's own (issue 34): two revolute joints and a prismatic one, an
     axis along no frame axis, inertial frames rotated and off the joint axes, a camera on a
     fixed joint and a two-finger gripper (one finger mimics the other) off the tool, to be
     locked. Its numbers are plausible for a 6 kg arm, not any product's. -->
<robot name="three_link_arm">
  <link name="base">
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0.03" ixy="0" ixz="0" iyy="0.03" iyz="0" izz="0.05"/>
    </inertial>
  </link>
  <joint name="shoulder_yaw" type="revolute">
    <parent link="base"/>
    <child link="upper"/>
    <origin xyz="0 0 0.2" rpy="0 0 0.3"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="150" velocity="3"/>
  </joint>
  <link name="upper">
    <inertial>
      <origin xyz="0.02 0.01 0.15" rpy="0.2 -0.1 0.4"/>
      <mass value="3.0"/>
      <inertia ixx="0.05" ixy="0.001" ixz="-0.002" iyy="0.045" iyz="0.0015" izz="0.012"/>
    </inertial>
  </link>
  <joint name="shoulder_pitch" type="revolute">
    <parent link="upper"/>
    <child link="fore"/>
    <origin xyz="0 0.05 0.3" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0.6 0.8"/>
    <limit lower="-2.0" upper="2.0" effort="100" velocity="3"/>
  </joint>
  <link name="fore">
    <inertial>
      <origin xyz="0.12 -0.01 0.02" rpy="-0.3 0.25 0.1"/>
      <mass value="2.0"/>
      <inertia ixx="0.004" ixy="0.0002" ixz="0.0001" iyy="0.021" iyz="-0.0003" izz="0.02"/>
    </inertial>
  </link>
  <joint name="camera_mount" type="fixed">
    <parent link="fore"/>
    <child link="camera"/>
    <origin xyz="0.1 0.04 0.03" rpy="0 -0.5 1.0"/>
  </joint>
  <link name="camera">
    <inertial>
      <origin xyz="0.01 0 0.005" rpy="0.1 0.2 0.3"/>
      <mass value="0.3"/>
      <inertia ixx="0.0003" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.00025"/>
    </inertial>
  </link>
  <joint name="slide" type="prismatic">
    <parent link="fore"/>
    <child link="carriage"/>
    <origin xyz="0.25 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="0.25" effort="200" velocity="0.5"/>
  </joint>
  <link name="carriage">
    <inertial>
      <origin xyz="0.05 0.005 -0.01" rpy="0 0.3 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0008" ixy="0" ixz="0.0001" iyy="0.0025" iyz="0" izz="0.0024"/>
    </inertial>
  </link>
  <joint name="tool_flange" type="fixed">
    <parent link="carriage"/>
    <child link="tool"/>
    <origin xyz="0.12 0 0" rpy="0 1.5707963267948966 0"/>
  </joint>
  <link name="tool"/>
  <joint name="finger_left" type="prismatic">
    <parent link="tool"/>
    <child link="left_finger"/>
    <origin xyz="0 0.01 0.03" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.03" effort="20" velocity="0.1"/>
  </joint>
  <link name="left_finger">
    <inertial>
      <origin xyz="0 0.005 0.02" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="0.00001" ixy="0" ixz="0" iyy="0.00001" iyz="0" izz="0.000004"/>
    </inertial>
  </link>
  <joint name="finger_right" type="prismatic">
    <parent link="tool"/>
    <child link="right_finger"/>
    <origin xyz="0 -0.01 0.03" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.03" effort="20" velocity="0.1"/>
    <mimic joint="finger_left" multiplier="1" offset="0"/>
  </joint>
  <link name="right_finger">
    <inertial>
      <origin xyz="0 -0.005 0.02" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="0.00001" ixy="0" ixz="0" iyy="0.00001" iyz="0" izz="0.000004"/>
    </inertial>
  </link>
</robot>
