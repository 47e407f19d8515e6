<?xml version="1.0"?>
<!--
  Stanford (Scheinman) arm, RRPRRR, written by hand for urdfcal.

  Kinematics: standard Denavit-Hartenberg table of the Robotics Toolbox
  (P. Corke, model "Stanford", after Stanford AIM-177, figure 2.3), in metres
  and radians:

      i   type   theta    d        a        alpha    joint limits
      1   R      q1       0.412    0        -pi/2    -170 .. 170 deg
      2   R      q2       0.154    0        +pi/2    -170 .. 170 deg
      3   P      -pi/2    q3       0.0203   0        12 .. 50 in (0.3048 .. 1.27 m)
      4   R      q4       0        0        -pi/2    -170 .. 170 deg
      5   R      q5       0        0        +pi/2     -90 ..  90 deg
      6   R      q6       0        0        0        -170 .. 170 deg

  Joint limits are the Toolbox's; effort and velocity limits are round values
  of ours.  Masses are the Toolbox's (Paul 1981), inertias are those of the
  simple shapes below, not the published ones.

  DH to URDF: a link i frame sits on joint i and moves with q_i; the fixed
  part of DH row i becomes the <origin> of joint i+1.  For the prismatic row
  Rz(-pi/2) Tz(q3) Tx(a3) = Tz(q3) Rz(-pi/2) Tx(a3), so joint_3 slides along
  the z of its origin frame and the constant Rz(-pi/2) Tx(0.0203) goes into
  joint_4's origin (xyz = "0 -0.0203 0", rpy = "0 0 -pi/2").  q3 = 0 is the
  DH zero and lies outside the stroke: stay within the limits.

  tool0 is the measured frame: 0.1 m from DH frame 6 (the wrist centre, d6 = 0)
  along its z, slightly off axis and turned by a few degrees.
-->
<robot name="stanford_arm">

  <material name="grey">
    <color rgba="0.6 0.6 0.6 1.0"/>
  </material>
  <material name="red">
    <color rgba="0.7 0.15 0.15 1.0"/>
  </material>
  <material name="orange">
    <color rgba="0.9 0.5 0.1 1.0"/>
  </material>

  <!-- ============================ links ============================ -->

  <!-- Mounting plate. -->
  <link name="base_link">
    <visual>
      <origin xyz="0 0 0.025" rpy="0 0 0"/>
      <geometry><box size="0.4 0.4 0.05"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.025" rpy="0 0 0"/>
      <geometry><box size="0.4 0.4 0.05"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.025" rpy="0 0 0"/>
      <mass value="20.0"/>
      <inertia ixx="0.2708" ixy="0" ixz="0" iyy="0.2708" iyz="0" izz="0.5333"/>
    </inertial>
  </link>

  <!-- Column turning about base z. -->
  <link name="link_1">
    <visual>
      <origin xyz="0 0 0.225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.1" length="0.35"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.225" rpy="0 0 0"/>
      <geometry><cylinder radius="0.1" length="0.35"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.225" rpy="0 0 0"/>
      <mass value="9.29"/>
      <inertia ixx="0.1181" ixy="0" ixz="0" iyy="0.1181" iyz="0" izz="0.04645"/>
    </inertial>
  </link>

  <!-- Shoulder housing: carries the boom, offset d2 = 0.154 along the shoulder axis. -->
  <link name="link_2">
    <visual>
      <origin xyz="0 0 0.077" rpy="0 0 0"/>
      <geometry><box size="0.14 0.14 0.2"/></geometry>
      <material name="red"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.077" rpy="0 0 0"/>
      <geometry><box size="0.14 0.14 0.2"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.077" rpy="0 0 0"/>
      <mass value="5.01"/>
      <inertia ixx="0.02488" ixy="0" ixz="0" iyy="0.02488" iyz="0" izz="0.01637"/>
    </inertial>
  </link>

  <!-- Boom: its frame is at the wrist end, the tube trails back along -z. -->
  <link name="link_3">
    <visual>
      <origin xyz="0 0 -0.45" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.9"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.45" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.9"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 -0.45" rpy="0 0 0"/>
      <mass value="4.25"/>
      <inertia ixx="0.2882" ixy="0" ixz="0" iyy="0.2882" iyz="0" izz="0.002603"/>
    </inertial>
  </link>

  <!-- Wrist roll. -->
  <link name="link_4">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.1"/></geometry>
      <material name="red"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.1"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.08"/>
      <inertia ixx="0.001575" ixy="0" ixz="0" iyy="0.001575" iyz="0" izz="0.00135"/>
    </inertial>
  </link>

  <!-- Wrist bend. -->
  <link name="link_5">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.08"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.08"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.63"/>
      <inertia ixx="0.000588" ixy="0" ixz="0" iyy="0.000588" iyz="0" izz="0.000504"/>
    </inertial>
  </link>

  <!-- Flange roll: DH frame 6 at the wrist centre, the disc sits a little further out. -->
  <link name="link_6">
    <visual>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.03"/></geometry>
      <material name="red"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.03"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="0.51"/>
      <inertia ixx="0.000153" ixy="0" ixz="0" iyy="0.000153" iyz="0" izz="0.0002295"/>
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

  <!-- Waist, about base z. -->
  <joint name="joint_1" type="revolute">
    <parent link="base_link"/>
    <child link="link_1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9671" upper="2.9671" effort="150" velocity="1.0"/>
  </joint>

  <!-- Shoulder: DH row 1, d1 = 0.412, alpha1 = -pi/2. -->
  <joint name="joint_2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0 0 0.412" rpy="-1.5707963267949 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9671" upper="2.9671" effort="150" velocity="1.0"/>
  </joint>

  <!-- Boom, PRISMATIC: DH row 2, d2 = 0.154, alpha2 = +pi/2; q3 is the boom extension in metres. -->
  <joint name="joint_3" type="prismatic">
    <parent link="link_2"/>
    <child link="link_3"/>
    <origin xyz="0 0 0.154" rpy="1.5707963267949 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.3048" upper="1.27" effort="400" velocity="0.5"/>
  </joint>

  <!-- Wrist roll: DH row 3, theta3 = -pi/2, a3 = 0.0203. -->
  <joint name="joint_4" type="revolute">
    <parent link="link_3"/>
    <child link="link_4"/>
    <origin xyz="0 -0.0203 0" rpy="0 0 -1.5707963267949"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9671" upper="2.9671" effort="20" velocity="2.0"/>
  </joint>

  <!-- Wrist bend: DH row 4, alpha4 = -pi/2. -->
  <joint name="joint_5" type="revolute">
    <parent link="link_4"/>
    <child link="link_5"/>
    <origin xyz="0 0 0" rpy="-1.5707963267949 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5708" upper="1.5708" effort="20" velocity="2.0"/>
  </joint>

  <!-- Flange roll: DH row 5, alpha5 = +pi/2; axes 4, 5, 6 meet at the wrist centre. -->
  <joint name="joint_6" type="revolute">
    <parent link="link_5"/>
    <child link="link_6"/>
    <origin xyz="0 0 0" rpy="1.5707963267949 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9671" upper="2.9671" effort="20" velocity="2.0"/>
  </joint>

  <!-- Tool: DH row 6 is the identity; 0.1 m along z, 5 mm off axis, small tilt. -->
  <joint name="tool0_joint" type="fixed">
    <parent link="link_6"/>
    <child link="tool0"/>
    <origin xyz="0 0.005 0.1" rpy="-0.04 0.06 0.15"/>
  </joint>

</robot>
