<?xml version="1.0"?>
<!--
  4-axis SCARA, RRPR, written by hand for urdfcal.

  Our own round numbers in the size class of the Epson LS6 / Adept Cobra 600
  (not a published table of either): shoulder axis 0.4 m above the floor,
  arm 1 = 0.325 m, arm 2 = 0.225 m, quill stroke 0 .. 0.2 m downwards.
  Limits: J1 +-132 deg, J2 +-150 deg, J3 0 .. 0.2 m, J4 +-360 deg, in the
  range catalogued for robots of this class; efforts are round values.

  Written the way vendor URDFs of SCARAs often are: every link frame keeps
  the base orientation (z up) and the quill joints point DOWN, so joint_3
  (prismatic) and joint_4 (revolute) both have axis "0 0 -1".  Their two
  axes are the same line (the ball-screw spline), which is the point of this
  sample: a prismatic joint followed by a coaxial revolute joint.

  tool0 is the measured frame: 0.1 m below the flange, 30 mm off the J4
  axis (so that J4 moves the tip), turned over (roll = pi) so that its z
  points out of the flange, plus a small tilt.
-->
<robot name="scara">

  <material name="white">
    <color rgba="0.9 0.9 0.9 1.0"/>
  </material>
  <material name="grey">
    <color rgba="0.5 0.5 0.5 1.0"/>
  </material>
  <material name="orange">
    <color rgba="0.9 0.5 0.1 1.0"/>
  </material>

  <!-- ============================ links ============================ -->

  <!-- Pedestal. -->
  <link name="base_link">
    <visual>
      <origin xyz="0 0 0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.1" length="0.35"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.175" rpy="0 0 0"/>
      <geometry><cylinder radius="0.1" length="0.35"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.175" rpy="0 0 0"/>
      <mass value="12.0"/>
      <inertia ixx="0.1525" ixy="0" ixz="0" iyy="0.1525" iyz="0" izz="0.06"/>
    </inertial>
  </link>

  <!-- Arm 1: 0.325 m along its x. -->
  <link name="link_1">
    <visual>
      <origin xyz="0.1625 0 0" rpy="0 0 0"/>
      <geometry><box size="0.4 0.12 0.08"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0.1625 0 0" rpy="0 0 0"/>
      <geometry><box size="0.4 0.12 0.08"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0.1625 0 0" rpy="0 0 0"/>
      <mass value="6.0"/>
      <inertia ixx="0.0104" ixy="0" ixz="0" iyy="0.0832" iyz="0" izz="0.0872"/>
    </inertial>
  </link>

  <!-- Arm 2: 0.225 m along its x, carries the quill at its end. -->
  <link name="link_2">
    <visual>
      <origin xyz="0.1125 0 0" rpy="0 0 0"/>
      <geometry><box size="0.3 0.1 0.07"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0.1125 0 0" rpy="0 0 0"/>
      <geometry><box size="0.3 0.1 0.07"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0.1125 0 0" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.004967" ixy="0" ixz="0" iyy="0.03163" iyz="0" izz="0.03333"/>
    </inertial>
  </link>

  <!-- Quill (ball-screw spline shaft), moves down with joint_3. -->
  <link name="link_3">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.015" length="0.3"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.015" length="0.3"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.006045" ixy="0" ixz="0" iyy="0.006045" iyz="0" izz="9e-05"/>
    </inertial>
  </link>

  <!-- Flange at the lower end of the quill, turns with joint_4. -->
  <link name="link_4">
    <visual>
      <origin xyz="0 0 -0.01" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.02"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.01" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.02"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 -0.01" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="7.75e-05" ixy="0" ixz="0" iyy="7.75e-05" iyz="0" izz="0.000135"/>
    </inertial>
  </link>

  <!-- Measured frame: z points down, out of the flange. -->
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

  <!-- J1 shoulder, about base z, 0.4 m up. -->
  <joint name="joint_1" type="revolute">
    <parent link="base_link"/>
    <child link="link_1"/>
    <origin xyz="0 0 0.4" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.3038" upper="2.3038" effort="80" velocity="7.3"/>
  </joint>

  <!-- J2 elbow, parallel to J1, 0.325 m out. -->
  <joint name="joint_2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0.325 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.618" upper="2.618" effort="40" velocity="12.5"/>
  </joint>

  <!-- J3 quill, PRISMATIC, positive q moves DOWN (axis -z). -->
  <joint name="joint_3" type="prismatic">
    <parent link="link_2"/>
    <child link="link_3"/>
    <origin xyz="0.225 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="0" upper="0.2" effort="150" velocity="1.1"/>
  </joint>

  <!-- J4 tool rotation about the quill axis, also pointing DOWN (axis -z). -->
  <joint name="joint_4" type="revolute">
    <parent link="link_3"/>
    <child link="link_4"/>
    <origin xyz="0 0 -0.15" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-6.2832" upper="6.2832" effort="10" velocity="40"/>
  </joint>

  <!-- Tool: 0.1 m down, 30 mm off the J4 axis, turned over plus a small tilt. -->
  <joint name="tool0_joint" type="fixed">
    <parent link="link_4"/>
    <child link="tool0"/>
    <origin xyz="0.03 0 -0.1" rpy="3.14159265358979 0.04 0.1"/>
  </joint>

</robot>
