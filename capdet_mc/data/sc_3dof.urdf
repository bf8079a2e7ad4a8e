<?xml version="1.0"?>
<!--
  The paper's chaser (Virgili-Llop & Romano 2019, Table 1; SPART's SC_3DoF model numbers):
  a 100 kg cube base with a fixed 5 kg post on its +z face and a 3-DoF arm (z, x, x).
  The root link is the free-flying base. Joint limits and efforts are Table 1's.
-->
<robot name="sc_3dof">
  <link name="Spacecraft">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="100.0"/>
      <inertia ixx="9.3" ixy="0" ixz="0" iyy="9.3" iyz="0" izz="9.3"/>
    </inertial>
    <visual><geometry><box size="0.75 0.75 0.75"/></geometry></visual>
    <collision><geometry><box size="0.75 0.75 0.75"/></geometry></collision>
  </link>

  <joint name="Post_Mount" type="fixed">
    <parent link="Spacecraft"/>
    <child link="Link_0"/>
    <origin xyz="0 0 0.375" rpy="0 0 0"/>
  </joint>
  <link name="Link_0">
    <inertial>
      <origin xyz="0 0 0.125" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/>
    </inertial>
  </link>

  <joint name="Joint_1" type="revolute">
    <parent link="Link_0"/>
    <child link="Link_1"/>
    <origin xyz="0 0 0.25" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="1.0" velocity="10.0"/>
  </joint>
  <link name="Link_1">
    <inertial>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <mass value="5.0"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/>
    </inertial>
  </link>

  <joint name="Joint_2" type="revolute">
    <parent link="Link_1"/>
    <child link="Link_2"/>
    <origin xyz="0 0 0.2" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.5707963267948966" upper="1.5707963267948966" effort="1.0" velocity="10.0"/>
  </joint>
  <link name="Link_2">
    <inertial>
      <origin xyz="0 0 0.375" rpy="0 0 0"/>
      <mass value="10.0"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/>
    </inertial>
  </link>

  <joint name="Joint_3" type="revolute">
    <parent link="Link_2"/>
    <child link="Link_3"/>
    <origin xyz="0 0 0.75" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.75" upper="1.75" effort="1.0" velocity="10.0"/>
  </joint>
  <link name="Link_3">
    <inertial>
      <origin xyz="0 0 0.375" rpy="0 0 0"/>
      <mass value="10.0"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/>
    </inertial>
  </link>

  <joint name="Joint_EE" type="fixed">
    <parent link="Link_3"/>
    <child link="Link_EE"/>
    <origin xyz="0 0 0.75" rpy="0 0 0"/>
  </joint>
  <link name="Link_EE"/>
</robot>
