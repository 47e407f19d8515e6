<?xml version="1.0"?>
<!-- A two-arm robot on a shared torso (a prismatic lift and a revolute yaw), written
     for urdfcal as a test layout for several tips in one fit: both arms hang off chest_link. -->
<robot name="dual_arm">
  <link name="base_link"/>
  <link name="torso_lift_link"/>
  <link name="chest_link"/>
  <link name="left_mount_link"/>
  <link name="left_link1"/>
  <link name="left_link2"/>
  <link name="left_link3"/>
  <link name="left_link4"/>
  <link name="left_link5"/>
  <link name="left_tool"/>
  <link name="right_mount_link"/>
  <link name="right_link1"/>
  <link name="right_link2"/>
  <link name="right_link3"/>
  <link name="right_link4"/>
  <link name="right_link5"/>
  <link name="right_tool"/>
  <joint name="torso_lift" type="prismatic">
    <parent link="base_link"/>
    <child link="torso_lift_link"/>
    <origin xyz="0 0 0.4" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="0.4" effort="100" velocity="1"/>
  </joint>
  <joint name="torso_yaw" type="revolute">
    <parent link="torso_lift_link"/>
    <child link="chest_link"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5" upper="1.5" effort="100" velocity="1"/>
  </joint>
  <joint name="left_mount" type="fixed">
    <parent link="chest_link"/>
    <child link="left_mount_link"/>
    <origin xyz="0 0.25 0.2" rpy="-1.5707963267948966 0 0"/>
  </joint>
  <joint name="left_j1" type="revolute">
    <parent link="left_mount_link"/>
    <child link="left_link1"/>
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" effort="100" velocity="1"/>
  </joint>
  <joint name="left_j2" type="revolute">
    <parent link="left_link1"/>
    <child link="left_link2"/>
    <origin xyz="0 0 0.1" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0" upper="2.0" effort="100" velocity="1"/>
  </joint>
  <joint name="left_j3" type="revolute">
    <parent link="left_link2"/>
    <child link="left_link3"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="100" velocity="1"/>
  </joint>
  <joint name="left_j4" type="revolute">
    <parent link="left_link3"/>
    <child link="left_link4"/>
    <origin xyz="0.25 0 0" rpy="0 -1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" effort="100" velocity="1"/>
  </joint>
  <joint name="left_j5" type="revolute">
    <parent link="left_link4"/>
    <child link="left_link5"/>
    <origin xyz="0 0 0.1" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0" upper="2.0" effort="100" velocity="1"/>
  </joint>
  <joint name="left_tool_joint" type="fixed">
    <parent link="left_link5"/>
    <child link="left_tool"/>
    <origin xyz="0.003 -0.004 0.1" rpy="0.05 -0.03 0.02"/>
  </joint>
  <joint name="right_mount" type="fixed">
    <parent link="chest_link"/>
    <child link="right_mount_link"/>
    <origin xyz="0 -0.25 0.2" rpy="1.5707963267948966 0 0"/>
  </joint>
  <joint name="right_j1" type="revolute">
    <parent link="right_mount_link"/>
    <child link="right_link1"/>
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" effort="100" velocity="1"/>
  </joint>
  <joint name="right_j2" type="revolute">
    <parent link="right_link1"/>
    <child link="right_link2"/>
    <origin xyz="0 0 0.1" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0" upper="2.0" effort="100" velocity="1"/>
  </joint>
  <joint name="right_j3" type="revolute">
    <parent link="right_link2"/>
    <child link="right_link3"/>
    <origin xyz="0.3 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.5" upper="2.5" effort="100" velocity="1"/>
  </joint>
  <joint name="right_j4" type="revolute">
    <parent link="right_link3"/>
    <child link="right_link4"/>
    <origin xyz="0.25 0 0" rpy="0 -1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8" upper="2.8" effort="100" velocity="1"/>
  </joint>
  <joint name="right_j5" type="revolute">
    <parent link="right_link4"/>
    <child link="right_link5"/>
    <origin xyz="0 0 0.1" rpy="0 1.5707963267948966 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0" upper="2.0" effort="100" velocity="1"/>
  </joint>
  <joint name="right_tool_joint" type="fixed">
    <parent link="right_link5"/>
    <child link="right_tool"/>
    <origin xyz="0.003 -0.004 0.1" rpy="0.05 -0.03 0.02"/>
  </joint>
</robot>
