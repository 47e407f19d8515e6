<?xml version="1.0"?>
<!--
  Cartesian gantry PPP with a 3R wrist (PPPRRR), written by hand for urdfcal.
  Our own numbers, not a vendor's.

  Strokes: x 1.0 m, y 1.0 m, z 0.5 m.  The bridge runs at 1.5 m; at q = 0 the
  carriage is in the (-x, +y) corner and the ram is fully up.  Prismatic
  axes are written the way they are wired, not the way they look nice:
    gantry_x   axis "1 0 0"
    gantry_y   axis "0 -1 0"   (positive q moves the carriage towards -y)
    gantry_z   axis "0 0 -1"   (positive q moves the ram DOWN)
  Wrist: wrist_1 about z (+-360 deg), wrist_2 about y with a 50 mm offset
  from the wrist_1 axis (+-120 deg), wrist_3 a CONTINUOUS joint whose frame
  is turned over (rpy "pi 0 0") so that the flange z points down, out of the
  wrist.  Efforts and velocities are round values.

  tool0 is the measured frame: 0.1 m along the flange z, 10 mm off axis,
  small tilt.
-->
<robot name="gantry">

  <material name="grey">
    <color rgba="0.5 0.5 0.5 1.0"/>
  </material>
  <material name="yellow">
    <color rgba="0.9 0.75 0.1 1.0"/>
  </material>
  <material name="orange">
    <color rgba="0.9 0.5 0.1 1.0"/>
  </material>

  <!-- ============================ links ============================ -->

  <!-- Floor frame of the gantry. -->
  <link name="base_link">
    <visual>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <geometry><box size="1.6 1.6 0.04"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <geometry><box size="1.6 1.6 0.04"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <mass value="100.0"/>
      <inertia ixx="21.35" ixy="0" ixz="0" iyy="21.35" iyz="0" izz="42.67"/>
    </inertial>
  </link>

  <!-- Bridge: a beam along y that travels along x. -->
  <link name="x_carriage">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.15 1.4 0.15"/></geometry>
      <material name="yellow"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.15 1.4 0.15"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="40.0"/>
      <inertia ixx="6.608" ixy="0" ixz="0" iyy="0.15" iyz="0" izz="6.608"/>
    </inertial>
  </link>

  <!-- Carriage running along the bridge. -->
  <link name="y_carriage">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.25 0.2 0.1"/></geometry>
      <material name="yellow"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.25 0.2 0.1"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="10.0"/>
      <inertia ixx="0.04167" ixy="0" ixz="0" iyy="0.06042" iyz="0" izz="0.08542"/>
    </inertial>
  </link>

  <!-- Vertical ram; its frame is at the lower end, the bar rises 0.7 m above it. -->
  <link name="z_ram">
    <visual>
      <origin xyz="0 0 0.35" rpy="0 0 0"/>
      <geometry><box size="0.08 0.08 0.7"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.35" rpy="0 0 0"/>
      <geometry><box size="0.08 0.08 0.7"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.35" rpy="0 0 0"/>
      <mass value="8.0"/>
      <inertia ixx="0.3309" ixy="0" ixz="0" iyy="0.3309" iyz="0" izz="0.008533"/>
    </inertial>
  </link>

  <!-- Wrist yaw housing. -->
  <link name="wrist_1_link">
    <visual>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.1"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.1"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 -0.05" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.003467" ixy="0" ixz="0" iyy="0.003467" iyz="0" izz="0.0036"/>
    </inertial>
  </link>

  <!-- Wrist pitch housing: a cylinder lying along its joint axis (y). -->
  <link name="wrist_2_link">
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963267949 0 0"/>
      <geometry><cylinder radius="0.045" length="0.1"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5707963267949 0 0"/>
      <geometry><cylinder radius="0.045" length="0.1"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0" rpy="1.5707963267949 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.002009" ixy="0" ixz="0" iyy="0.002009" iyz="0" izz="0.001519"/>
    </inertial>
  </link>

  <!-- Flange; its z points down, out of the wrist. -->
  <link name="wrist_3_link">
    <visual>
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.02"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.02"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <mass value="0.4"/>
      <inertia ixx="0.0001733" ixy="0" ixz="0" iyy="0.0001733" iyz="0" izz="0.00032"/>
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

  <!-- X axis: the bridge travels along base x at 1.5 m height. -->
  <joint name="gantry_x" type="prismatic">
    <parent link="base_link"/>
    <child link="x_carriage"/>
    <origin xyz="-0.5 0 1.5" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="1.0" effort="2000" velocity="1.0"/>
  </joint>

  <!-- Y axis: written as -y; the carriage starts at y = +0.5 and travels to -0.5. -->
  <joint name="gantry_y" type="prismatic">
    <parent link="x_carriage"/>
    <child link="y_carriage"/>
    <origin xyz="0 0.5 -0.15" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0" upper="1.0" effort="1000" velocity="1.0"/>
  </joint>

  <!-- Z axis: written as -z; positive q lowers the ram by up to 0.5 m. -->
  <joint name="gantry_z" type="prismatic">
    <parent link="y_carriage"/>
    <child link="z_ram"/>
    <origin xyz="0.15 0 -0.2" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="0" upper="0.5" effort="800" velocity="0.5"/>
  </joint>

  <!-- Wrist yaw about z at the lower end of the ram. -->
  <joint name="wrist_1" type="revolute">
    <parent link="z_ram"/>
    <child link="wrist_1_link"/>
    <origin xyz="0 0 -0.05" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="50" velocity="3.0"/>
  </joint>

  <!-- Wrist pitch about y, 50 mm off the wrist_1 axis. -->
  <joint name="wrist_2" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0.05 0 -0.12" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.0944" upper="2.0944" effort="30" velocity="3.0"/>
  </joint>

  <!-- Flange roll, CONTINUOUS (only effort and velocity limits); frame turned over. -->
  <joint name="wrist_3" type="continuous">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0 -0.1" rpy="3.14159265358979 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="15" velocity="5.0"/>
  </joint>

  <!-- Tool: 0.1 m along the flange z, 10 mm off axis, small tilt. -->
  <joint name="tool0_joint" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="tool0"/>
    <origin xyz="0.01 0 0.1" rpy="0.03 0.02 -0.15"/>
  </joint>

</robot>
