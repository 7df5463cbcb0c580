<?xml version="1.0"?>
<!--
  rrbot: the RRP arm of the RBE 500 course project, the one robot model velkin has.
  The simulator, the kinematics, the controller's feed-forward and the Rerun view all load this file.

  Differences from the original URDF, each deliberate:
  - pi is written in full precision (the original's 3.1416 put the tip 1.6e-5 m off);
  - a massless-in-practice `tool` link sits at the bottom tip of link3, so that z = q3;
  - link3's inertia uses its own length (2.2 m); the original used link2's;
  - joints 1 and 2 carry a velocity limit (2 rad/s) and an effort limit (100 N m), which the
    original left out; joint 3 keeps the original's 0..2.1 m, 50 N, 10 m/s.
  Every box is 0.1 x 0.1 x L with mass 1 kg: ixx = iyy = (w^2 + L^2) / 12, izz = 2 w^2 / 12.
-->
<robot name="rrbot">
  <link name="world"/>

  <joint name="fixed" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <link name="base_link">
    <visual>
      <origin xyz="0 0 1" rpy="0 0 0"/>
      <geometry><box size="0.1 0.1 2"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 1" rpy="0 0 0"/>
      <geometry><box size="0.1 0.1 2"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0 0 1" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.33416666666666667" ixy="0" ixz="0" iyy="0.33416666666666667" iyz="0" izz="0.0016666666666666668"/>
    </inertial>
  </link>

  <joint name="joint1" type="continuous">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 2" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="100" velocity="2"/>
    <dynamics damping="0.7"/>
  </joint>

  <link name="link1">
    <visual>
      <origin xyz="0.45 0 0.05" rpy="0 -1.5707963267948966 0"/>
      <geometry><box size="0.1 0.1 1"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.45 0 0.05" rpy="0 -1.5707963267948966 0"/>
      <geometry><box size="0.1 0.1 1"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0.45 0 0.05" rpy="0 -1.5707963267948966 0"/>
      <mass value="1"/>
      <inertia ixx="0.08416666666666667" ixy="0" ixz="0" iyy="0.08416666666666667" iyz="0" izz="0.0016666666666666668"/>
    </inertial>
  </link>

  <joint name="joint2" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.9 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="100" velocity="2"/>
    <dynamics damping="0.7"/>
  </joint>

  <link name="link2">
    <visual>
      <origin xyz="0.45 0 0.05" rpy="0 -1.5707963267948966 0"/>
      <geometry><box size="0.1 0.1 1"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.45 0 0.05" rpy="0 -1.5707963267948966 0"/>
      <geometry><box size="0.1 0.1 1"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0.45 0 0.05" rpy="0 -1.5707963267948966 0"/>
      <mass value="1"/>
      <inertia ixx="0.08416666666666667" ixy="0" ixz="0" iyy="0.08416666666666667" iyz="0" izz="0.0016666666666666668"/>
    </inertial>
  </link>

  <!-- Rolled by pi with axis (0, 0, -1): +q3 moves link3 up. -->
  <joint name="joint3" type="prismatic">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.95 0 0.05" rpy="3.141592653589793 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="0" upper="2.1" effort="50" velocity="10"/>
    <dynamics damping="0.7"/>
  </joint>

  <link name="link3">
    <visual>
      <origin xyz="0.05 0 1.05" rpy="0 0 0"/>
      <geometry><box size="0.1 0.1 2.2"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.05 0 1.05" rpy="0 0 0"/>
      <geometry><box size="0.1 0.1 2.2"/></geometry>
    </collision>
    <inertial>
      <origin xyz="0.05 0 1.05" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="0.4041666666666667" ixy="0" ixz="0" iyy="0.4041666666666667" iyz="0" izz="0.0016666666666666668"/>
    </inertial>
  </link>

  <!-- The tool frame: the bottom tip of link3, its z axis pointing out of the tip (down). -->
  <joint name="tool_joint" type="fixed">
    <parent link="link3"/>
    <child link="tool"/>
    <origin xyz="0.05 0 2.15" rpy="0 0 0"/>
  </joint>

  <link name="tool">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1e-6"/>
      <inertia ixx="1e-12" ixy="0" ixz="0" iyy="1e-12" iyz="0" izz="1e-12"/>
    </inertial>
  </link>
</robot>
