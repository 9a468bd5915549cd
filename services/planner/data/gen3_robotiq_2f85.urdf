<?xml version="1.0"?>
<!-- holoplan's own model of the Kinova Gen3 7-DoF arm (no vision module) with a Robotiq 2F-85 gripper.
     Kinematics: the joint table of Kinova's published description (origins, axes, limits and
     velocities written exactly as published, rounded 3.1416 / 1.5708 included, so FK matches
     the reference poses to 1e-9). Collision: one capsule per link (capsule axis = local z of the
     collision origin, centred on it; length = segment length), conservative wrappers of the CAD
     meshes, APPROXIMATE, not manufacturer data. The gripper is one box: the union of
     its open and closed shapes, in end_effector_link.
     Accelerations are not in this file: see model.rs (GEN3_ACCELERATION_LIMITS_RAD_S2). -->
<robot name="gen3_robotiq_2f85">
  <link name="base_link">
    <collision name="base_link_capsule">
      <origin xyz="-0.004323 -6.3e-05 0.081993" rpy="0 0 0"/>
      <geometry><capsule radius="0.05077" length="0.163764"/></geometry>
    </collision>
  </link>
  <link name="shoulder_link">
    <collision name="shoulder_link_capsule">
      <origin xyz="0 -0.006935 -0.0732885" rpy="0 0 0"/>
      <geometry><capsule radius="0.052992" length="0.112385"/></geometry>
    </collision>
  </link>
  <link name="half_arm_1_link">
    <collision name="half_arm_1_link_capsule">
      <origin xyz="-9e-06 -0.1088375 -0.011488" rpy="-1.5707963267948966 0 0"/>
      <geometry><capsule radius="0.051113" length="0.228267"/></geometry>
    </collision>
  </link>
  <link name="half_arm_2_link">
    <collision name="half_arm_2_link_capsule">
      <origin xyz="0 -0.004117 -0.1187115" rpy="0 0 0"/>
      <geometry><capsule radius="0.051736" length="0.194417"/></geometry>
    </collision>
  </link>
  <link name="forearm_link">
    <collision name="forearm_link_capsule">
      <origin xyz="0 -0.107246 -0.019072" rpy="-1.5707963267948966 0 0"/>
      <geometry><capsule radius="0.047718" length="0.221626"/></geometry>
    </collision>
  </link>
  <link name="spherical_wrist_1_link">
    <collision name="spherical_wrist_1_link_capsule">
      <origin xyz="-1e-06 -0.009594 -0.060839" rpy="0 0 0"/>
      <geometry><capsule radius="0.044595" length="0.092314"/></geometry>
    </collision>
  </link>
  <link name="spherical_wrist_2_link">
    <collision name="spherical_wrist_2_link_capsule">
      <origin xyz="0 -0.0582355 -0.009769" rpy="-1.5707963267948966 0 0"/>
      <geometry><capsule radius="0.044595" length="0.118525"/></geometry>
    </collision>
  </link>
  <link name="bracelet_link">
    <collision name="bracelet_link_capsule">
      <origin xyz="0 -0.000995 -0.042166" rpy="0 0 0"/>
      <geometry><capsule radius="0.038496" length="0.04407"/></geometry>
    </collision>
  </link>
  <joint name="joint_1" type="continuous">
    <origin xyz="0 0 0.15643" rpy="3.1416 2.7629E-18 -4.9305E-36"/>
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <axis xyz="0 0 1"/>
    <limit effort="39" velocity="1.3963"/>
  </joint>
  <joint name="joint_2" type="revolute">
    <origin xyz="0 0.005375 -0.12838" rpy="1.5708 2.1343E-17 -1.1102E-16"/>
    <parent link="shoulder_link"/>
    <child link="half_arm_1_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.24" upper="2.24" effort="39" velocity="1.3963"/>
  </joint>
  <joint name="joint_3" type="continuous">
    <origin xyz="0 -0.21038 -0.006375" rpy="-1.5708 1.2326E-32 -2.9122E-16"/>
    <parent link="half_arm_1_link"/>
    <child link="half_arm_2_link"/>
    <axis xyz="0 0 1"/>
    <limit effort="39" velocity="1.3963"/>
  </joint>
  <joint name="joint_4" type="revolute">
    <origin xyz="0 0.006375 -0.21038" rpy="1.5708 -6.6954E-17 -1.6653E-16"/>
    <parent link="half_arm_2_link"/>
    <child link="forearm_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.57" upper="2.57" effort="39" velocity="1.3963"/>
  </joint>
  <joint name="joint_5" type="continuous">
    <origin xyz="0 -0.20843 -0.006375" rpy="-1.5708 2.2204E-16 -6.373E-17"/>
    <parent link="forearm_link"/>
    <child link="spherical_wrist_1_link"/>
    <axis xyz="0 0 1"/>
    <limit effort="9" velocity="1.2218"/>
  </joint>
  <joint name="joint_6" type="revolute">
    <origin xyz="0 0.00017505 -0.10593" rpy="1.5708 9.2076E-28 -8.2157E-15"/>
    <parent link="spherical_wrist_1_link"/>
    <child link="spherical_wrist_2_link"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.09" upper="2.09" effort="9" velocity="1.2218"/>
  </joint>
  <joint name="joint_7" type="continuous">
    <origin xyz="0 -0.10593 -0.00017505" rpy="-1.5708 -5.5511E-17 9.6396E-17"/>
    <parent link="spherical_wrist_2_link"/>
    <child link="bracelet_link"/>
    <axis xyz="0 0 1"/>
    <limit effort="9" velocity="1.2218"/>
  </joint>
  <link name="end_effector_link"/>
  <joint name="end_effector" type="fixed">
    <origin xyz="0 0 -0.0615250000000001" rpy="3.14159265358979 1.09937075168372E-32 0"/>
    <parent link="bracelet_link"/>
    <child link="end_effector_link"/>
  </joint>
  <link name="tool_frame"/>
  <joint name="tool_frame_joint" type="fixed">
    <origin xyz="0 0 0.120" rpy="0 0 0"/>
    <parent link="end_effector_link"/>
    <child link="tool_frame"/>
  </joint>
  <!-- Robotiq 2F-85: frame = end_effector_link; collision = open-and-closed bounding box -->
  <link name="robotiq_2f_85_link">
    <collision name="robotiq_2f_85_box">
      <origin xyz="0 0 0.0801325" rpy="0 0 0"/>
      <geometry><box size="0.14845 0.075 0.165745"/></geometry>
    </collision>
  </link>
  <joint name="gripper_mount_joint" type="fixed">
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <parent link="end_effector_link"/>
    <child link="robotiq_2f_85_link"/>
  </joint>
</robot>
