<?xml version="1.0"?>
<!--
  mixed_chain: a made-up 6-joint arm (RRPRRR) that packs in the cases a URDF
  reader and writer must survive.  Written by hand for urdfcal; the numbers
  are ours and mean nothing physical.

  Chain base_link -> tool0, actuated joints in order j1 .. j6:
    j1  revolute    axis "0 0 1"
    j2  revolute    axis "0 0 -1"        ANTI-PARALLEL to j1 (0.206 m apart)
        bracket_joint  FIXED with a rotation in its origin (between j2 and j3)
    j3  prismatic   axis "0 1 0"         prismatic in the middle of the chain
    j4  revolute    NO <axis> element    URDF default "1 0 0"
    j5  revolute    axis "1 0 0"         PARALLEL to j4 (0.28 m apart)
        wrist_mount_joint  FIXED, origin with xyz only (no rpy attribute)
    j6  continuous  axis "0 0.6 0.8"     skew unit axis; NO <origin> (identity)
        tool0_joint  FIXED to the measured frame tool0
  Side branches hanging off links of the chain (not part of the chain):
    camera_joint, camera_optical_joint   fixed, from bracket
    finger_left_joint                    prismatic, from link_6
    finger_right_joint                   prismatic, <mimic> of finger_left_joint
  Also: <transmission>, <gazebo>, <ros2_control>, <dynamics>, <calibration>,
  <safety_controller>, XML comments, a custom attribute (vendor_serial on j2)
  and an unknown tag (<vendor_calibration> inside j2).  An exporter that
  edits this file should keep all of them.
-->
<robot name="mixed_chain">

  <material name="grey">
    <color rgba="0.5 0.5 0.5 1.0"/>
  </material>
  <material name="blue">
    <color rgba="0.2 0.3 0.8 1.0"/>
  </material>
  <material name="orange">
    <color rgba="0.9 0.5 0.1 1.0"/>
  </material>

  <!-- ===================== the chain, in order ===================== -->

  <link name="base_link">
    <visual>
      <origin xyz="0 0 0.025" rpy="0 0 0"/>
      <geometry><box size="0.3 0.3 0.05"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.025" rpy="0 0 0"/>
      <geometry><box size="0.3 0.3 0.05"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.025" rpy="0 0 0"/>
      <mass value="10.0"/>
      <inertia ixx="0.07708" ixy="0" ixz="0" iyy="0.07708" iyz="0" izz="0.15"/>
    </inertial>
  </link>

  <joint name="j1" type="revolute">
    <parent link="base_link"/>
    <child link="link_1"/>
    <origin xyz="0 0 0.25" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9671" upper="2.9671" effort="150" velocity="2.0"/>
    <safety_controller soft_lower_limit="-2.9" soft_upper_limit="2.9" k_position="15" k_velocity="10"/>
  </joint>

  <link name="link_1">
    <visual>
      <origin xyz="0.1 0.025 0.06" rpy="0 0 0"/>
      <geometry><box size="0.28 0.1 0.08"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0.1 0.025 0.06" rpy="0 0 0"/>
      <geometry><box size="0.28 0.1 0.08"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0.1 0.025 0.06" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0.006833" ixy="0" ixz="0" iyy="0.03533" iyz="0" izz="0.03683"/>
    </inertial>
  </link>

  <!-- Anti-parallel to j1: same direction line-wise, opposite sign. -->
  <joint name="j2" type="revolute" vendor_serial="MC-J2-0042">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0.2 0.05 0.12" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-2.618" upper="2.618" effort="100" velocity="2.0"/>
    <dynamics damping="0.5" friction="0.1"/>
    <!-- Not URDF: a vendor's own record, must survive a round trip. -->
    <vendor_calibration date="2024-05-01" encoder_offset="1234" gear_ratio="101"/>
  </joint>

  <link name="link_2">
    <visual>
      <origin xyz="0.06 0 0.03" rpy="0 0 0"/>
      <geometry><box size="0.16 0.08 0.08"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0.06 0 0.03" rpy="0 0 0"/>
      <geometry><box size="0.16 0.08 0.08"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0.06 0 0.03" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.0032" ixy="0" ixz="0" iyy="0.008" iyz="0" izz="0.008"/>
    </inertial>
  </link>

  <!-- Fixed joint between two actuated joints, with a rotation. -->
  <joint name="bracket_joint" type="fixed">
    <parent link="link_2"/>
    <child link="bracket"/>
    <origin xyz="0.12 0 0.06" rpy="0.3 -0.2 0.5"/>
  </joint>

  <link name="bracket">
    <visual>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <geometry><box size="0.1 0.1 0.04"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <geometry><box size="0.1 0.1 0.04"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.0009667" ixy="0" ixz="0" iyy="0.0009667" iyz="0" izz="0.001667"/>
    </inertial>
  </link>

  <!-- Prismatic in the middle of the chain, stroke on both sides of zero. -->
  <joint name="j3" type="prismatic">
    <parent link="bracket"/>
    <child link="slider"/>
    <origin xyz="0.05 0 0.05" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.1" upper="0.2" effort="300" velocity="0.5"/>
  </joint>

  <link name="slider">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.06 0.2 0.06"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.06 0.2 0.06"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.00545" ixy="0" ixz="0" iyy="0.0009" iyz="0" izz="0.00545"/>
    </inertial>
  </link>

  <!-- No <axis> element on purpose: the URDF default is "1 0 0". -->
  <joint name="j4" type="revolute">
    <parent link="slider"/>
    <child link="link_4"/>
    <origin xyz="0.08 0 0.04" rpy="0 0 0"/>
    <limit lower="-2.0944" upper="2.0944" effort="60" velocity="2.5"/>
    <calibration rising="0.0"/>
  </joint>

  <link name="link_4">
    <visual>
      <origin xyz="0.025 0 0.14" rpy="0 0 0"/>
      <geometry><box size="0.06 0.06 0.3"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0.025 0 0.14" rpy="0 0 0"/>
      <geometry><box size="0.06 0.06 0.3"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0.025 0 0.14" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.0156" ixy="0" ixz="0" iyy="0.0156" iyz="0" izz="0.0012"/>
    </inertial>
  </link>

  <!-- Parallel to j4 (written out this time), offset 0.28 m along z. -->
  <joint name="j5" type="revolute">
    <parent link="link_4"/>
    <child link="link_5"/>
    <origin xyz="0.05 0 0.28" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2.5" upper="2.5" effort="40" velocity="3.0"/>
  </joint>

  <link name="link_5">
    <visual>
      <origin xyz="0 0 0.11" rpy="0 0 0"/>
      <geometry><box size="0.05 0.05 0.24"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.11" rpy="0 0 0"/>
      <geometry><box size="0.05 0.05 0.24"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.11" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.00601" ixy="0" ixz="0" iyy="0.00601" iyz="0" izz="0.0005"/>
    </inertial>
  </link>

  <!-- Second fixed joint in the chain; its origin has xyz only. -->
  <joint name="wrist_mount_joint" type="fixed">
    <parent link="link_5"/>
    <child link="wrist_mount"/>
    <origin xyz="0.02 0 0.27"/>
  </joint>

  <link name="wrist_mount">
    <visual>
      <origin xyz="0 0 -0.025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.05"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.025" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.05"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 -0.025" rpy="0 0 0"/>
      <mass value="0.4"/>
      <inertia ixx="0.0001733" ixy="0" ixz="0" iyy="0.0001733" iyz="0" izz="0.00018"/>
    </inertial>
  </link>

  <!-- Continuous, skew unit axis, and no <origin> element (identity). -->
  <joint name="j6" type="continuous">
    <parent link="wrist_mount"/>
    <child link="link_6"/>
    <axis xyz="0 0.6 0.8"/>
    <limit effort="10" velocity="4.0"/>
  </joint>

  <link name="link_6">
    <visual>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.04"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.04"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.0002198" ixy="0" ixz="0" iyy="0.0002198" iyz="0" izz="0.0003063"/>
    </inertial>
  </link>

  <!-- The measured frame, between the fingers. -->
  <joint name="tool0_joint" type="fixed">
    <parent link="link_6"/>
    <child link="tool0"/>
    <origin xyz="0 0.02 0.12" rpy="0.1 -0.05 0.2"/>
  </joint>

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

  <!-- ============ side branches (not part of the chain) ============ -->

  <!-- Camera on the bracket, with the usual optical frame (z forward). -->
  <joint name="camera_joint" type="fixed">
    <parent link="bracket"/>
    <child link="camera_link"/>
    <origin xyz="0 -0.06 0.04" rpy="0 0.4 0"/>
  </joint>

  <link name="camera_link">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.03 0.1 0.03"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.03 0.1 0.03"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="9.083e-05" ixy="0" ixz="0" iyy="1.5e-05" iyz="0" izz="9.083e-05"/>
    </inertial>
  </link>

  <joint name="camera_optical_joint" type="fixed">
    <parent link="camera_link"/>
    <child link="camera_optical_frame"/>
    <origin xyz="0.015 0 0" rpy="-1.5707963267949 0 -1.5707963267949"/>
  </joint>

  <link name="camera_optical_frame">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.01 0.01 0.01"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.01 0.01 0.01"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="1.667e-07" ixy="0" ixz="0" iyy="1.667e-07" iyz="0" izz="1.667e-07"/>
    </inertial>
  </link>

  <!-- Two-finger gripper on link_6: the right finger mimics the left one. -->
  <joint name="finger_left_joint" type="prismatic">
    <parent link="link_6"/>
    <child link="finger_left"/>
    <origin xyz="0 0 0.06" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.1"/>
  </joint>

  <link name="finger_left">
    <visual>
      <origin xyz="0 0.01 0.025" rpy="0 0 0"/>
      <geometry><box size="0.01 0.02 0.05"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0.01 0.025" rpy="0 0 0"/>
      <geometry><box size="0.01 0.02 0.05"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0.01 0.025" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="1.208e-05" ixy="0" ixz="0" iyy="1.083e-05" iyz="0" izz="2.083e-06"/>
    </inertial>
  </link>

  <joint name="finger_right_joint" type="prismatic">
    <parent link="link_6"/>
    <child link="finger_right"/>
    <origin xyz="0 0 0.06" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="0.04" effort="20" velocity="0.1"/>
    <mimic joint="finger_left_joint" multiplier="1" offset="0"/>
  </joint>

  <link name="finger_right">
    <visual>
      <origin xyz="0 -0.01 0.025" rpy="0 0 0"/>
      <geometry><box size="0.01 0.02 0.05"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 -0.01 0.025" rpy="0 0 0"/>
      <geometry><box size="0.01 0.02 0.05"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 -0.01 0.025" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="1.208e-05" ixy="0" ixz="0" iyy="1.083e-05" iyz="0" izz="2.083e-06"/>
    </inertial>
  </link>

  <!-- ================= ROS control and simulation ================== -->

  <!-- ROS 1 style transmissions. -->
  <transmission name="j1_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="j1">
      <hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface>
    </joint>
    <actuator name="j1_motor">
      <hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface>
      <mechanicalReduction>100</mechanicalReduction>
    </actuator>
  </transmission>

  <transmission name="j3_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="j3">
      <hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface>
    </joint>
    <actuator name="j3_motor">
      <hardwareInterface>hardware_interface/PositionJointInterface</hardwareInterface>
      <mechanicalReduction>628.3</mechanicalReduction>
    </actuator>
  </transmission>

  <!-- ROS 2 control, mock hardware. -->
  <ros2_control name="MixedChainSystem" type="system">
    <hardware>
      <plugin>mock_components/GenericSystem</plugin>
    </hardware>
    <joint name="j1">
      <command_interface name="position">
        <param name="min">-2.9671</param>
        <param name="max">2.9671</param>
      </command_interface>
      <state_interface name="position">
        <param name="initial_value">0.0</param>
      </state_interface>
      <state_interface name="velocity"/>
    </joint>
    <joint name="j2">
      <command_interface name="position"/>
      <state_interface name="position"/>
    </joint>
    <joint name="j3">
      <command_interface name="position"/>
      <state_interface name="position"/>
    </joint>
    <joint name="j4">
      <command_interface name="position"/>
      <state_interface name="position"/>
    </joint>
    <joint name="j5">
      <command_interface name="position"/>
      <state_interface name="position"/>
    </joint>
    <joint name="j6">
      <command_interface name="velocity"/>
      <state_interface name="position"/>
      <state_interface name="velocity"/>
    </joint>
    <joint name="finger_left_joint">
      <command_interface name="position"/>
      <state_interface name="position"/>
    </joint>
  </ros2_control>

  <gazebo>
    <plugin filename="libgazebo_ros2_control.so" name="gazebo_ros2_control">
      <parameters>config/mixed_chain_controllers.yaml</parameters>
    </plugin>
  </gazebo>

  <gazebo reference="link_2">
    <material>Gazebo/Blue</material>
    <selfCollide>false</selfCollide>
  </gazebo>

  <gazebo reference="camera_link">
    <sensor type="camera" name="camera">
      <update_rate>30.0</update_rate>
      <camera>
        <horizontal_fov>1.047</horizontal_fov>
        <image><width>640</width><height>480</height><format>R8G8B8</format></image>
        <clip><near>0.05</near><far>5.0</far></clip>
      </camera>
    </sensor>
  </gazebo>

</robot>
