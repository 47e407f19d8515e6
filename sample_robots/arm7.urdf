<?xml version="1.0"?>
<!--
  7-DOF arm with iiwa-like kinematics, written by hand for urdfcal.

  Our own simplified numbers (not KUKA's): all link frames keep the base
  orientation at q = 0 and the axes alternate z / y / z / -y / z / y / z as in
  the LBR iiwa.  Lengths along the arm:
      base -> A1 0.15, A1 -> A2 0.19, A2 -> A3 0.20, A3 -> A4 0.20,
      A4 -> A5 0.20, A5 -> A6 0.20, A6 -> A7 0.08, A7 -> flange 0.045
  so shoulder (A2) to elbow (A4) and elbow to wrist (A6) are 0.4 m each.
  Joint limits and speeds are the ones published for the LBR iiwa 14 R820
  (+-170/120/170/120/170/120/175 deg); efforts are its rated torques, rounded.

  At q = 0 the arm stands straight up: A1, A3, A5 and A7 are one line and
  A2, A4 and A6 are parallel.  That pose is singular; use other poses to
  measure.

  The chain ends in two fixed joints: link_7 -> flange -> tool0.  tool0 is
  the measured frame, 0.1 m along the flange z, 8 mm off axis, small tilt.
-->
<robot name="arm7">

  <material name="grey">
    <color rgba="0.75 0.75 0.75 1.0"/>
  </material>
  <material name="orange">
    <color rgba="0.9 0.5 0.1 1.0"/>
  </material>

  <!-- ============================ links ============================ -->

  <link name="base_link">
    <visual>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.1" length="0.15"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.1" length="0.15"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0.02188" ixy="0" ixz="0" iyy="0.02188" iyz="0" izz="0.025"/>
    </inertial>
  </link>

  <link name="link_1">
    <visual>
      <origin xyz="0 0 0.095" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.19"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.095" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.19"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.095" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.01693" ixy="0" ixz="0" iyy="0.01693" iyz="0" izz="0.0098"/>
    </inertial>
  </link>

  <link name="link_2">
    <visual>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.2"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.2"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.01823" ixy="0" ixz="0" iyy="0.01823" iyz="0" izz="0.0098"/>
    </inertial>
  </link>

  <link name="link_3">
    <visual>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.0127" ixy="0" ixz="0" iyy="0.0127" iyz="0" izz="0.0054"/>
    </inertial>
  </link>

  <link name="link_4">
    <visual>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <mass value="2.7"/>
      <inertia ixx="0.01143" ixy="0" ixz="0" iyy="0.01143" iyz="0" izz="0.00486"/>
    </inertial>
  </link>

  <link name="link_5">
    <visual>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.2"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.2"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <mass value="1.7"/>
      <inertia ixx="0.006729" ixy="0" ixz="0" iyy="0.006729" iyz="0" izz="0.002125"/>
    </inertial>
  </link>

  <link name="link_6">
    <visual>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.08"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.08"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.04" rpy="0 0 0"/>
      <mass value="1.8"/>
      <inertia ixx="0.002085" ixy="0" ixz="0" iyy="0.002085" iyz="0" izz="0.00225"/>
    </inertial>
  </link>

  <link name="link_7">
    <visual>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.045"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.045"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.0225" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.0001706" ixy="0" ixz="0" iyy="0.0001706" iyz="0" izz="0.00024"/>
    </inertial>
  </link>

  <!-- Mounting flange (ISO 9409 face), a frame of its own. -->
  <link name="flange">
    <visual>
      <origin xyz="0 0 -0.005" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.01"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.005" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.01"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 -0.005" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="1.167e-05" ixy="0" ixz="0" iyy="1.167e-05" iyz="0" izz="2.25e-05"/>
    </inertial>
  </link>

  <!-- Measured frame: the tip of a short tool. -->
  <link name="tool0">
    <visual>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <geometry><cylinder radius="0.01" length="0.04"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <geometry><cylinder radius="0.01" length="0.04"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 -0.02" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="7.917e-06" ixy="0" ixz="0" iyy="7.917e-06" iyz="0" izz="2.5e-06"/>
    </inertial>
  </link>

  <!-- ============================ joints =========================== -->

  <joint name="joint_a1" type="revolute">
    <parent link="base_link"/>
    <child link="link_1"/>
    <origin xyz="0 0 0.15" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9671" upper="2.9671" effort="320" velocity="1.4835"/>
  </joint>

  <joint name="joint_a2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0 0 0.19" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0944" upper="2.0944" effort="320" velocity="1.4835"/>
  </joint>

  <joint name="joint_a3" type="revolute">
    <parent link="link_2"/>
    <child link="link_3"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9671" upper="2.9671" effort="176" velocity="1.7453"/>
  </joint>

  <!-- Elbow: axis -y, as in the iiwa (positive q bends the other way from A2). -->
  <joint name="joint_a4" type="revolute">
    <parent link="link_3"/>
    <child link="link_4"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-2.0944" upper="2.0944" effort="176" velocity="1.309"/>
  </joint>

  <joint name="joint_a5" type="revolute">
    <parent link="link_4"/>
    <child link="link_5"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9671" upper="2.9671" effort="110" velocity="2.2689"/>
  </joint>

  <joint name="joint_a6" type="revolute">
    <parent link="link_5"/>
    <child link="link_6"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0944" upper="2.0944" effort="40" velocity="2.3562"/>
  </joint>

  <joint name="joint_a7" type="revolute">
    <parent link="link_6"/>
    <child link="link_7"/>
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0543" upper="3.0543" effort="40" velocity="2.3562"/>
  </joint>

  <joint name="flange_joint" type="fixed">
    <parent link="link_7"/>
    <child link="flange"/>
    <origin xyz="0 0 0.045" rpy="0 0 0"/>
  </joint>

  <!-- Tool: 0.1 m along the flange z, 8 mm off axis, small tilt. -->
  <joint name="tool0_joint" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0 0.008 0.1" rpy="0.02 -0.05 0.25"/>
  </joint>

</robot>
