<?xml version="1.0"?>
<!--
  tpqp uvms4: intervention AUV with a 4-joint electric arm (slew, shoulder, elbow, wrist roll),
  mounted under the bow. Reach from the shoulder to the tool: 0.87 m.
  Joint ranges and speeds (0.6-1.5 rad/s) are those of current electric subsea
  arms. Units: metres, radians, seconds, kilograms.
-->
<robot name="uvms4">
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
    <limit lower="-2.6" upper="2.6" velocity="0.8" effort="80"/>
  </joint>
  <link name="arm_link_1">
    <inertial>
      <origin xyz="0 0 0.0500" rpy="0 0 0"/>
      <mass value="2.5"/>
      <inertia ixx="0.00365" ixy="0" ixz="0" iyy="0.00365" iyz="0" izz="0.00313"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0500" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.1"/></geometry>
    </visual>
  </link>
  <!-- joint 2: shoulder pitch -->
  <joint name="arm_joint_2" type="revolute">
    <parent link="arm_link_1"/>
    <child link="arm_link_2"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-1.6" upper="1.6" velocity="0.6" effort="150"/>
  </joint>
  <link name="arm_link_2">
    <inertial>
      <origin xyz="0 0 0.1750" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.03250" ixy="0" ixz="0" iyy="0.03250" iyz="0" izz="0.00375"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.1750" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.35"/></geometry>
    </visual>
  </link>
  <!-- joint 3: elbow (bends forward, never straight) -->
  <joint name="arm_joint_3" type="revolute">
    <parent link="arm_link_2"/>
    <child link="arm_link_3"/>
    <origin xyz="0 0 0.35" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0.1" upper="2.6" velocity="0.6" effort="100"/>
  </joint>
  <link name="arm_link_3">
    <inertial>
      <origin xyz="0 0 0.1500" rpy="0 0 0"/>
      <mass value="2.5"/>
      <inertia ixx="0.02002" ixy="0" ixz="0" iyy="0.02002" iyz="0" izz="0.00253"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.1500" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.3"/></geometry>
    </visual>
  </link>
  <!-- joint 4: wrist roll -->
  <joint name="arm_joint_4" type="revolute">
    <parent link="arm_link_3"/>
    <child link="arm_link_4"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.05" upper="3.05" velocity="1.2" effort="30"/>
  </joint>
  <link name="arm_link_4">
    <inertial>
      <origin xyz="0 0 0.0300" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.00070" ixy="0" ixz="0" iyy="0.00070" iyz="0" izz="0.00080"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0300" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.06"/></geometry>
    </visual>
  </link>
  <!-- Tool frame: the tool centre point between the gripper jaws. -->
  <link name="tool"/>
  <joint name="tool_mount" type="fixed">
    <parent link="arm_link_4"/>
    <child link="tool"/>
    <origin xyz="0 0 0.14" rpy="0 0 0"/>
  </joint>
</robot>
