<?xml version="1.0"?>
<!--
  A 6R arm of our own round numbers with collision primitives that it can drive
  into its own pedestal and into the floor: the test robot of `urdfcal plan
  with collision checks` (tests/test_collision.py). Most uniformly random
  configurations within its limits collide.

  Pedestal: a cylinder of radius 0.2 m standing on the floor (z = 0 in
  base_link) up to the shoulder turntable at 0.25 m. Shoulder axis (y) 0.4 m
  above the floor, upper arm 0.6 m, forearm 0.6 m to the wrist roll, wrist
  pitch 0.1 m further, flange 0.08 m after it; axes z / y / y / z / y / z.
  Limits are wide (about +-170, +-149, +-160, +-172, +-115, +-172 degrees),
  so the upper arm can swing down past the pedestal and the forearm fold back
  onto it. At q = 0 the arm stands straight up and touches nothing but its
  neighbours.

  tool0 is the measured frame, 0.1 m out of the flange along its z axis,
  slightly off axis and turned by a few degrees; it carries a spherical
  reflector (collision sphere of radius 25 mm).
-->
<robot name="arm6_collision">

  <material name="grey">
    <color rgba="0.6 0.6 0.6 1.0"/>
  </material>
  <material name="orange">
    <color rgba="0.9 0.5 0.1 1.0"/>
  </material>
  <material name="blue">
    <color rgba="0.2 0.3 0.7 1.0"/>
  </material>

  <!-- Pedestal standing on the floor (its bottom face at z = 0). -->
  <link name="base_link">
    <visual>
      <origin xyz="0 0 0.125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.2" length="0.25"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.125" rpy="0 0 0"/>
      <geometry><cylinder radius="0.2" length="0.25"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.125" rpy="0 0 0"/>
      <mass value="30.0"/>
      <inertia ixx="0.4563" ixy="0" ixz="0" iyy="0.4563" iyz="0" izz="0.6"/>
    </inertial>
  </link>

  <!-- Shoulder housing: turns about the pedestal's z axis. -->
  <link name="link_1">
    <visual>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.1" length="0.15"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.1" length="0.15"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <mass value="8.0"/>
      <inertia ixx="0.035" ixy="0" ixz="0" iyy="0.035" iyz="0" izz="0.04"/>
    </inertial>
  </link>

  <!-- Upper arm: 0.6 m from the shoulder axis to the elbow axis, along its z. -->
  <link name="link_2">
    <visual>
      <origin xyz="0 0 0.3" rpy="0 0 0"/>
      <geometry><box size="0.08 0.08 0.6"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.3" rpy="0 0 0"/>
      <geometry><box size="0.08 0.08 0.6"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.3" rpy="0 0 0"/>
      <mass value="6.0"/>
      <inertia ixx="0.1832" ixy="0" ixz="0" iyy="0.1832" iyz="0" izz="0.0064"/>
    </inertial>
  </link>

  <!-- Forearm: 0.6 m from the elbow axis to the wrist, along its z. -->
  <link name="link_3">
    <visual>
      <origin xyz="0 0 0.3" rpy="0 0 0"/>
      <geometry><box size="0.07 0.07 0.6"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.3" rpy="0 0 0"/>
      <geometry><box size="0.07 0.07 0.6"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.3" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.1216" ixy="0" ixz="0" iyy="0.1216" iyz="0" izz="0.0033"/>
    </inertial>
  </link>

  <!-- Wrist roll housing. -->
  <link name="link_4">
    <visual>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.1"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.1"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0013" ixy="0" ixz="0" iyy="0.0013" iyz="0" izz="0.001"/>
    </inertial>
  </link>

  <!-- Wrist pitch housing. -->
  <link name="link_5">
    <visual>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><box size="0.06 0.06 0.08"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><box size="0.06 0.06 0.08"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.0005" ixy="0" ixz="0" iyy="0.0005" iyz="0" izz="0.0004"/>
    </inertial>
  </link>

  <!-- Flange. -->
  <link name="link_6">
    <visual>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.03"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.03"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.015" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0002"/>
    </inertial>
  </link>

  <!-- Measured frame: a spherical reflector of 25 mm radius centred on it. -->
  <link name="tool0">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.025"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.025"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="2.5e-05" ixy="0" ixz="0" iyy="2.5e-05" iyz="0" izz="2.5e-05"/>
    </inertial>
  </link>

  <joint name="joint_1" type="revolute">
    <parent link="base_link"/>
    <child link="link_1"/>
    <origin xyz="0 0 0.25" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.967" upper="2.967" effort="150" velocity="2.0"/>
  </joint>

  <joint name="joint_2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0 0 0.15" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.6" upper="2.6" effort="150" velocity="2.0"/>
  </joint>

  <joint name="joint_3" type="revolute">
    <parent link="link_2"/>
    <child link="link_3"/>
    <origin xyz="0 0 0.6" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.8" upper="2.8" effort="80" velocity="2.5"/>
  </joint>

  <joint name="joint_4" type="revolute">
    <parent link="link_3"/>
    <child link="link_4"/>
    <origin xyz="0 0 0.6" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0" upper="3.0" effort="30" velocity="3.0"/>
  </joint>

  <joint name="joint_5" type="revolute">
    <parent link="link_4"/>
    <child link="link_5"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.0" effort="30" velocity="3.0"/>
  </joint>

  <joint name="joint_6" type="revolute">
    <parent link="link_5"/>
    <child link="link_6"/>
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0" upper="3.0" effort="20" velocity="4.0"/>
  </joint>

  <joint name="tool_joint" type="fixed">
    <parent link="link_6"/>
    <child link="tool0"/>
    <origin xyz="0.004 -0.003 0.1" rpy="0.03 -0.02 0.05"/>
  </joint>

</robot>
