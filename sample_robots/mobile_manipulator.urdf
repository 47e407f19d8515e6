<?xml version="1.0"?>
<!--
  Mobile manipulator, written by hand for urdfcal (issue 20; our own round numbers, in
  the class of a Fetch-like robot, not copied from any published URDF).

  base_link (mobile base, fixed: its wheels are not modelled)
    torso_lift_joint    prismatic z, 0 ... 0.4 m     -> torso_lift_link
      head_pan_joint    revolute z                   -> head_pan_link
        head_tilt_joint revolute y                   -> head_tilt_link
          head_camera_joint          fixed           -> head_camera_link
            head_camera_optical_joint fixed (z forward, x right, y down) -> head_camera_optical_frame
      shoulder_pan_joint ... wrist_roll_joint: 7R arm, axes z y x y x y x -> wrist_roll_link
        gripper_joint   fixed                        -> gripper_link
          target_joint  fixed (a checkerboard or LED on the gripper) -> target_link

  The head camera (observer head_camera_optical_frame) watches the target
  (tip target_link); their common ancestor is torso_lift_link, so the torso joint
  does not change what the camera measures.  Limits and efforts are round values of
  ours; inertias are those of the boxes and cylinders.  Licence: the repository's
  (BSD 3-Clause), like the other sample robots.
-->
<robot name="mobile_manipulator">

  <material name="grey">
    <color rgba="0.75 0.75 0.75 1.0"/>
  </material>
  <material name="orange">
    <color rgba="0.9 0.5 0.1 1.0"/>
  </material>
  <material name="white">
    <color rgba="1 1 1 1.0"/>
  </material>

  <!-- ============================ links ============================ -->

  <link name="base_link">
    <visual>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <geometry><box size="0.5 0.5 0.3"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <geometry><box size="0.5 0.5 0.3"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.15" rpy="0 0 0"/>
      <mass value="40"/>
      <inertia ixx="1.13333" ixy="0" ixz="0" iyy="1.13333" iyz="0" izz="1.66667"/>
    </inertial>
  </link>
  <link name="torso_lift_link">
    <visual>
      <origin xyz="-0.05 0 0.4" rpy="0 0 0"/>
      <geometry><box size="0.25 0.3 0.8"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="-0.05 0 0.4" rpy="0 0 0"/>
      <geometry><box size="0.25 0.3 0.8"/></geometry>
    </collision>
    <inertial>
      <origin xyz="-0.05 0 0.4" rpy="0 0 0"/>
      <mass value="10"/>
      <inertia ixx="0.608333" ixy="0" ixz="0" iyy="0.585417" iyz="0" izz="0.127083"/>
    </inertial>
  </link>
  <link name="head_pan_link">
    <visual>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><box size="0.15 0.15 0.1"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <geometry><box size="0.15 0.15 0.1"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0.05" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.0040625" ixy="0" ixz="0" iyy="0.0040625" iyz="0" izz="0.005625"/>
    </inertial>
  </link>
  <link name="head_tilt_link">
    <visual>
      <origin xyz="0.03 0 0" rpy="0 0 0"/>
      <geometry><box size="0.1 0.25 0.08"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0.03 0 0" rpy="0 0 0"/>
      <geometry><box size="0.1 0.25 0.08"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0.03 0 0" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.00574167" ixy="0" ixz="0" iyy="0.00136667" iyz="0" izz="0.00604167"/>
    </inertial>
  </link>
  <link name="head_camera_link">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.03 0.12 0.03"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.03 0.12 0.03"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="0.000255" ixy="0" ixz="0" iyy="3e-05" iyz="0" izz="0.000255"/>
    </inertial>
  </link>
  <link name="head_camera_optical_frame">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.01 0.01 0.01"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.01 0.01 0.01"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="1.66667e-07" ixy="0" ixz="0" iyy="1.66667e-07" iyz="0" izz="1.66667e-07"/>
    </inertial>
  </link>
  <link name="shoulder_pan_link">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="2.5"/>
      <inertia ixx="0.00525" ixy="0" ixz="0" iyy="0.00525" iyz="0" izz="0.0045"/>
    </inertial>
  </link>
  <link name="shoulder_lift_link">
    <visual>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <geometry><box size="0.2 0.1 0.1"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <geometry><box size="0.2 0.1 0.1"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <mass value="2.5"/>
      <inertia ixx="0.00416667" ixy="0" ixz="0" iyy="0.0104167" iyz="0" izz="0.0104167"/>
    </inertial>
  </link>
  <link name="upperarm_roll_link">
    <visual>
      <origin xyz="0.07 0 0" rpy="0 1.570796327 0"/>
      <geometry><cylinder radius="0.05" length="0.15"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0.07 0 0" rpy="0 1.570796327 0"/>
      <geometry><cylinder radius="0.05" length="0.15"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0.07 0 0" rpy="0 1.570796327 0"/>
      <mass value="2"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.0025"/>
    </inertial>
  </link>
  <link name="elbow_flex_link">
    <visual>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <geometry><box size="0.2 0.09 0.09"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <geometry><box size="0.2 0.09 0.09"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <mass value="2"/>
      <inertia ixx="0.0027" ixy="0" ixz="0" iyy="0.00801667" iyz="0" izz="0.00801667"/>
    </inertial>
  </link>
  <link name="forearm_roll_link">
    <visual>
      <origin xyz="0.06 0 0" rpy="0 1.570796327 0"/>
      <geometry><cylinder radius="0.045" length="0.12"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0.06 0 0" rpy="0 1.570796327 0"/>
      <geometry><cylinder radius="0.045" length="0.12"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0.06 0 0" rpy="0 1.570796327 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.00255938" ixy="0" ixz="0" iyy="0.00255938" iyz="0" izz="0.00151875"/>
    </inertial>
  </link>
  <link name="wrist_flex_link">
    <visual>
      <origin xyz="0.07 0 0" rpy="0 0 0"/>
      <geometry><box size="0.14 0.08 0.08"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0.07 0 0" rpy="0 0 0"/>
      <geometry><box size="0.14 0.08 0.08"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0.07 0 0" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.00128" ixy="0" ixz="0" iyy="0.0026" iyz="0" izz="0.0026"/>
    </inertial>
  </link>
  <link name="wrist_roll_link">
    <visual>
      <origin xyz="0.03 0 0" rpy="0 1.570796327 0"/>
      <geometry><cylinder radius="0.04" length="0.06"/></geometry>
      <material name="orange"/>
    </visual>
    <collision>
      <origin xyz="0.03 0 0" rpy="0 1.570796327 0"/>
      <geometry><cylinder radius="0.04" length="0.06"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0.03 0 0" rpy="0 1.570796327 0"/>
      <mass value="0.6"/>
      <inertia ixx="0.00042" ixy="0" ixz="0" iyy="0.00042" iyz="0" izz="0.00048"/>
    </inertial>
  </link>
  <link name="gripper_link">
    <visual>
      <origin xyz="0.05 0 0" rpy="0 0 0"/>
      <geometry><box size="0.1 0.12 0.06"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0.05 0 0" rpy="0 0 0"/>
      <geometry><box size="0.1 0.12 0.06"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0.05 0 0" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.0012" ixy="0" ixz="0" iyy="0.000906667" iyz="0" izz="0.00162667"/>
    </inertial>
  </link>
  <link name="target_link">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.005 0.12 0.09"/></geometry>
      <material name="white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.005 0.12 0.09"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.0001875" ixy="0" ixz="0" iyy="6.77083e-05" iyz="0" izz="0.000120208"/>
    </inertial>
  </link>

  <!-- ============================ joints ============================ -->

  <joint name="torso_lift_joint" type="prismatic">
    <parent link="base_link"/>
    <child link="torso_lift_link"/>
    <origin xyz="-0.08 0 0.35" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.4" effort="450" velocity="0.1"/>
  </joint>
  <joint name="head_pan_joint" type="revolute">
    <parent link="torso_lift_link"/>
    <child link="head_pan_link"/>
    <origin xyz="0.05 0 0.82" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.57" upper="1.57" effort="8" velocity="1.5"/>
  </joint>
  <joint name="head_tilt_joint" type="revolute">
    <parent link="head_pan_link"/>
    <child link="head_tilt_link"/>
    <origin xyz="0.14 0 0.06" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.76" upper="1.45" effort="8" velocity="1.5"/>
  </joint>
  <joint name="head_camera_joint" type="fixed">
    <parent link="head_tilt_link"/>
    <child link="head_camera_link"/>
    <origin xyz="0.055 0.0125 0.042" rpy="0 0.01 0"/>
  </joint>
  <joint name="head_camera_optical_joint" type="fixed">
    <parent link="head_camera_link"/>
    <child link="head_camera_optical_frame"/>
    <origin xyz="0.002 0.02 0" rpy="-1.570796327 0 -1.570796327"/>
  </joint>
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="torso_lift_link"/>
    <child link="shoulder_pan_link"/>
    <origin xyz="0.12 0 0.38" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.6" upper="1.6" effort="33" velocity="1.25"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_pan_link"/>
    <child link="shoulder_lift_link"/>
    <origin xyz="0.117 0 0.06" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.22" upper="1.52" effort="131" velocity="1.45"/>
  </joint>
  <joint name="upperarm_roll_joint" type="revolute">
    <parent link="shoulder_lift_link"/>
    <child link="upperarm_roll_link"/>
    <origin xyz="0.219 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.1" upper="3.1" effort="76" velocity="1.57"/>
  </joint>
  <joint name="elbow_flex_joint" type="revolute">
    <parent link="upperarm_roll_link"/>
    <child link="elbow_flex_link"/>
    <origin xyz="0.133 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.25" upper="2.25" effort="66" velocity="1.52"/>
  </joint>
  <joint name="forearm_roll_joint" type="revolute">
    <parent link="elbow_flex_link"/>
    <child link="forearm_roll_link"/>
    <origin xyz="0.197 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.1" upper="3.1" effort="29" velocity="1.57"/>
  </joint>
  <joint name="wrist_flex_joint" type="revolute">
    <parent link="forearm_roll_link"/>
    <child link="wrist_flex_link"/>
    <origin xyz="0.1245 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-2.16" upper="2.16" effort="25" velocity="2.26"/>
  </joint>
  <joint name="wrist_roll_joint" type="revolute">
    <parent link="wrist_flex_link"/>
    <child link="wrist_roll_link"/>
    <origin xyz="0.1385 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-3.1" upper="3.1" effort="18" velocity="2.26"/>
  </joint>
  <joint name="gripper_joint" type="fixed">
    <parent link="wrist_roll_link"/>
    <child link="gripper_link"/>
    <origin xyz="0.166 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="target_joint" type="fixed">
    <parent link="gripper_link"/>
    <child link="target_link"/>
    <origin xyz="0.11 0.006 0.004" rpy="0.02 -0.015 0.03"/>
  </joint>
</robot>
