<?xml version="1.0"?>
<!--
  Unimation PUMA 560, 6R, written by hand for urdfcal.

  Kinematics: standard Denavit-Hartenberg table of the Robotics Toolbox
  (P. Corke, model "Puma560", after Corke & Armstrong-Helouvry, ICRA 1994),
  in metres and radians:

      i   theta   d         a        alpha    joint limits (deg)
      1   q1      0.672     0        +pi/2    -160 .. 160
      2   q2      0         0.4318   0         -45 .. 225
      3   q3      0.15005   0.0203   -pi/2    -225 ..  45
      4   q4      0.4318    0        +pi/2    -110 .. 170
      5   q5      0         0        -pi/2    -100 .. 100
      6   q6      0         0        0        -266 .. 266

  d1 = 0.672 m is the height of the shoulder axis above the mounting surface
  (the Toolbox keeps it as d1; older tables put it in a base transform).
  d3 = 0.15005 m is the Toolbox value (Craig's textbook uses 0.1244 m, other
  sources 0.1254 m with a3 = 0.0191 m).  Joint limits are the Toolbox's
  (Wang & Chen 1991); effort and velocity limits are round values of ours.

  DH to URDF: a link i frame sits on joint i and turns with q_i; the fixed
  part Tz(d_i) Tx(a_i) Rx(alpha_i) of DH row i becomes the <origin> of joint
  i+1, i.e. xyz = "a_i 0 d_i", rpy = "alpha_i 0 0".  The zero position is the
  DH zero position (arm "L" shaped, upper arm along base x).

  tool0 is the measured frame: 0.1 m out of the flange along its z axis,
  slightly off axis and turned by a few degrees.
-->
<robot name="puma560">

  <material name="grey">
    <color rgba="0.6 0.6 0.6 1.0"/>
  </material>
  <material name="blue">
    <color rgba="0.2 0.3 0.7 1.0"/>
  </material>
  <material name="orange">
    <color rgba="0.9 0.5 0.1 1.0"/>
  </material>

  <!-- ============================ links ============================ -->

  <!-- Mounting plate on the floor. -->
  <link name="base_link">
    <visual>
      <origin xyz="0 0 0.025" rpy="0 0 0"/>
      <geometry><box size="0.35 0.35 0.05"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.025" rpy="0 0 0"/>
      <geometry><box size="0.35 0.35 0.05"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.025" rpy="0 0 0"/>
      <mass value="15.0"/>
      <inertia ixx="0.1562" ixy="0" ixz="0" iyy="0.1562" iyz="0" izz="0.3062"/>
    </inertial>
  </link>

  <!-- Waist: the column that turns about base z up to the shoulder. -->
  <link name="link_1">
    <visual>
      <origin xyz="0 0 0.35" rpy="0 0 0"/>
      <geometry><cylinder radius="0.1" length="0.6"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.35" rpy="0 0 0"/>
      <geometry><cylinder radius="0.1" length="0.6"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.35" rpy="0 0 0"/>
      <mass value="12.0"/>
      <inertia ixx="0.39" ixy="0" ixz="0" iyy="0.39" iyz="0" izz="0.06"/>
    </inertial>
  </link>

  <!-- Upper arm: from the shoulder axis to the elbow axis along its x. -->
  <link name="link_2">
    <visual>
      <origin xyz="0.2159 0 0" rpy="0 0 0"/>
      <geometry><box size="0.5 0.12 0.12"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0.2159 0 0" rpy="0 0 0"/>
      <geometry><box size="0.5 0.12 0.12"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0.2159 0 0" rpy="0 0 0"/>
      <mass value="17.4"/>
      <inertia ixx="0.04176" ixy="0" ixz="0" iyy="0.3834" iyz="0" izz="0.3834"/>
    </inertial>
  </link>

  <!-- Elbow housing: spans the shoulder offset d3 along the elbow axis. -->
  <link name="link_3">
    <visual>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.16"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.07" length="0.16"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <mass value="4.8"/>
      <inertia ixx="0.01612" ixy="0" ixz="0" iyy="0.01612" iyz="0" izz="0.01176"/>
    </inertial>
  </link>

  <!-- Forearm: rolls about its own axis (z), wrist centre at z = d4. -->
  <link name="link_4">
    <visual>
      <origin xyz="0 0 0.2159" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.43"/></geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.2159" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.43"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.2159" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.03183" ixy="0" ixz="0" iyy="0.03183" iyz="0" izz="0.002025"/>
    </inertial>
  </link>

  <!-- Wrist bend. -->
  <link name="link_5">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.09"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.09"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.00086" ixy="0" ixz="0" iyy="0.00086" iyz="0" izz="0.00064"/>
    </inertial>
  </link>

  <!-- Flange: its frame is DH frame 6 (d6 = 0, so it sits on the wrist centre). -->
  <link name="link_6">
    <visual>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.02"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><cylinder radius="0.03" length="0.02"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="5.167e-05" ixy="0" ixz="0" iyy="5.167e-05" iyz="0" izz="9e-05"/>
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
    <limit lower="-2.7925" upper="2.7925" effort="100" velocity="1.5"/>
  </joint>

  <!-- Shoulder: DH row 1, d1 = 0.672, alpha1 = +pi/2. -->
  <joint name="joint_2" type="revolute">
    <parent link="link_1"/>
    <child link="link_2"/>
    <origin xyz="0 0 0.672" rpy="1.5707963267949 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.7854" upper="3.9270" effort="180" velocity="1.5"/>
  </joint>

  <!-- Elbow: DH row 2, a2 = 0.4318; parallel to the shoulder axis. -->
  <joint name="joint_3" type="revolute">
    <parent link="link_2"/>
    <child link="link_3"/>
    <origin xyz="0.4318 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.9270" upper="0.7854" effort="90" velocity="1.5"/>
  </joint>

  <!-- Forearm roll: DH row 3, d3 = 0.15005, a3 = 0.0203, alpha3 = -pi/2. -->
  <joint name="joint_4" type="revolute">
    <parent link="link_3"/>
    <child link="link_4"/>
    <origin xyz="0.0203 0 0.15005" rpy="-1.5707963267949 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.9199" upper="2.9671" effort="20" velocity="3.0"/>
  </joint>

  <!-- Wrist bend: DH row 4, d4 = 0.4318, alpha4 = +pi/2. -->
  <joint name="joint_5" type="revolute">
    <parent link="link_4"/>
    <child link="link_5"/>
    <origin xyz="0 0 0.4318" rpy="1.5707963267949 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7453" upper="1.7453" effort="20" velocity="3.0"/>
  </joint>

  <!-- Flange roll: DH row 5, alpha5 = -pi/2; axes 4, 5, 6 meet at the wrist centre. -->
  <joint name="joint_6" type="revolute">
    <parent link="link_5"/>
    <child link="link_6"/>
    <origin xyz="0 0 0" rpy="-1.5707963267949 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-4.6426" upper="4.6426" effort="20" velocity="3.0"/>
  </joint>

  <!-- Tool: DH row 6 is the identity; 0.1 m along flange z, 5 mm off axis, small tilt. -->
  <joint name="tool0_joint" type="fixed">
    <parent link="link_6"/>
    <child link="tool0"/>
    <origin xyz="0.005 0 0.1" rpy="0.05 -0.03 0.2"/>
  </joint>

</robot>
