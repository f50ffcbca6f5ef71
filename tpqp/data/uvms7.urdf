<?xml version="1.0"?>
<!--
  tpqp uvms7: intervention AUV with a 7-joint electric arm (SRS-like: slew, shoulder, roll, elbow, roll, wrist pitch, wrist roll),
  mounted under the bow. Reach from the shoulder to the tool: 1.00 m.
  Joint ranges and speeds (0.6-1.5 rad/s) are those of current electric subsea
  arms. Units: metres, radians, seconds, kilograms.
-->
<robot name="uvms7">
  <!--
    Vehicle: an intervention AUV of the Girona 500 class, 1.5 m long, 1.0 m wide,
    0.9 m tall, about 160 kg in air. Frame base_link at the geometric centre,
    x forward (surge), y to port, z up (ROS REP-103 FLU body frame).
    No floating joint here: build with
    pin.buildModelFromUrdf(path, pin.JointModelFreeFlyer()).
  -->
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="160.0"/>
      <inertia ixx="24.0" ixy="0" ixz="0" iyy="41.0" iyz="0" izz="43.0"/>
    </inertial>
    <visual>
      <geometry><box size="1.5 1.0 0.9"/></geometry>
    </visual>
    <collision>
      <geometry><box size="1.5 1.0 0.9"/></geometry>
    </collision>
  </link>

  <!--
    Camera: ROS optical convention (z along the optical axis, x right, y down in
    the image), at the bow, looking forward and 30 deg down.
  -->
  <link name="camera"/>
  <joint name="camera_mount" type="fixed">
    <parent link="base_link"/>
    <child link="camera"/>
    <origin xyz="0.74 0 -0.25" rpy="-2.0943951023931953 0 -1.5707963267948966"/>
  </joint>

  <!-- Arm base under the bow; its z axis points down (vehicle -z). -->
  <link name="arm_base_link">
    <inertial>
      <mass value="4.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
    <visual><geometry><cylinder radius="0.07" length="0.08"/></geometry></visual>
  </link>
  <joint name="arm_mount" type="fixed">
    <parent link="base_link"/>
    <child link="arm_base_link"/>
    <origin xyz="0.62 0 -0.45" rpy="3.141592653589793 0 0"/>
  </joint>

  <!-- joint 1: slew -->
  <joint name="arm_joint_1" type="revolute">
    <parent link="arm_base_link"/>
    <child link="arm_link_1"/>
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" velocity="0.9" effort="120"/>
  </joint>
  <link name="arm_link_1">
    <inertial>
      <origin xyz="0 0 0.0500" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.00520" ixy="0" ixz="0" iyy="0.00520" iyz="0" izz="0.00540"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0500" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.1"/></geometry>
    </visual>
  </link>
  <!-- joint 2: shoulder pitch -->
  <joint name="arm_joint_2" type="revolute">
    <parent link="arm_link_1"/>
    <child link="arm_link_2"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.7" upper="1.7" velocity="0.6" effort="250"/>
  </joint>
  <link name="arm_link_2">
    <inertial>
      <origin xyz="0 0 0.1000" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.01693" ixy="0" ixz="0" iyy="0.01693" iyz="0" izz="0.00720"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.1000" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
    </visual>
  </link>
  <!-- joint 3: upper-arm roll -->
  <joint name="arm_joint_3" type="revolute">
    <parent link="arm_link_2"/>
    <child link="arm_link_3"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" velocity="0.9" effort="120"/>
  </joint>
  <link name="arm_link_3">
    <inertial>
      <origin xyz="0 0 0.1100" rpy="0 0 0"/>
      <mass value="3.5"/>
      <inertia ixx="0.01676" ixy="0" ixz="0" iyy="0.01676" iyz="0" izz="0.00529"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.1100" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.22"/></geometry>
    </visual>
  </link>
  <!-- joint 4: elbow (bends forward, never straight) -->
  <joint name="arm_joint_4" type="revolute">
    <parent link="arm_link_3"/>
    <child link="arm_link_4"/>
    <origin xyz="0 0 0.22" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.1" upper="2.7" velocity="0.6" effort="180"/>
  </joint>
  <link name="arm_link_4">
    <inertial>
      <origin xyz="0 0 0.0900" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.00997" ixy="0" ixz="0" iyy="0.00997" iyz="0" izz="0.00375"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0900" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.18"/></geometry>
    </visual>
  </link>
  <!-- joint 5: forearm roll -->
  <joint name="arm_joint_5" type="revolute">
    <parent link="arm_link_4"/>
    <child link="arm_link_5"/>
    <origin xyz="0 0 0.18" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" velocity="1.2" effort="60"/>
  </joint>
  <link name="arm_link_5">
    <inertial>
      <origin xyz="0 0 0.0850" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.00583" ixy="0" ixz="0" iyy="0.00583" iyz="0" izz="0.00202"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0850" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.17"/></geometry>
    </visual>
  </link>
  <!-- joint 6: wrist pitch -->
  <joint name="arm_joint_6" type="revolute">
    <parent link="arm_link_5"/>
    <child link="arm_link_6"/>
    <origin xyz="0 0 0.17" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.9" upper="1.9" velocity="1.2" effort="60"/>
  </joint>
  <link name="arm_link_6">
    <inertial>
      <origin xyz="0 0 0.0350" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.00137" ixy="0" ixz="0" iyy="0.00137" iyz="0" izz="0.00152"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0350" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.07"/></geometry>
    </visual>
  </link>
  <!-- joint 7: wrist roll -->
  <joint name="arm_joint_7" type="revolute">
    <parent link="arm_link_6"/>
    <child link="arm_link_7"/>
    <origin xyz="0 0 0.07" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.05" upper="3.05" velocity="1.5" effort="30"/>
  </joint>
  <link name="arm_link_7">
    <inertial>
      <origin xyz="0 0 0.0400" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.00093" ixy="0" ixz="0" iyy="0.00093" iyz="0" izz="0.00080"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0400" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.08"/></geometry>
    </visual>
  </link>
  <!-- Tool frame: the tool centre point between the gripper jaws. -->
  <link name="tool"/>
  <joint name="tool_mount" type="fixed">
    <parent link="arm_link_7"/>
    <child link="tool"/>
    <origin xyz="0 0 0.16" rpy="0 0 0"/>
  </joint>
</robot>
