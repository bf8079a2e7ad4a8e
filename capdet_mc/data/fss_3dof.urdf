<?xml version="1.0"?>
<!--
  The chaser Floating Spacecraft Simulator of the POSEIDYN air-bearing table (Virgili-Llop & Romano 2019,
  Table 2): a 13 kg, 0.28 kg m^2, 0.27 x 0.27 m base and a three-link planar arm whose joints all turn
  about the table normal.

  Frames. The root link is the free-flying base (SPART's convention, as capdet_mc/model/chaser.py reads
  it). Its frame follows capdet_mc.guidance.pipeline.initial_chaser_state, which points the base's +z at the target
  at t = 0 (Table 1: "pointing toward the target"): base +z is the front face (the arm's mount face) and
  base +x is the TABLE NORMAL (up). Every joint axis is therefore +x of its link frame, i.e. the table's
  z axis; a positive joint angle turns the arm counter-clockwise seen from above. The arm lies in the
  base's y-z plane; at zero angles it points straight out of the front face (+z).

  Choices where the paper is silent (stated here and in the experiment's report):
  * Arm mount: Joint_1 sits at the centre of the front face, 0.135 m ahead of the base CoM, at the
    height of the base CoM (every CoM lies in one horizontal plane, so a planar force or joint torque
    has no out-of-plane moment and the 3-D guidance keeps the motion planar).
  * The base CoM is at the base frame origin (no lever between the thrusters' force point and the base
    origin).
  * Link CoMs at mid-length (0.19 m from their joint); link 3's (with the gripper) 0.09 m from Joint_3.
  * Out-of-plane inertias (about base y/z; they never act on the table, where the air bearings carry
    roll and pitch, and a planar motion of the 3-D model never excites them): base 0.25 kg m^2 about
    both horizontal axes; modular links 0.0364 kg m^2 about the horizontal axis across the link and
    0.0031 kg m^2 (2.9 kg x 0.08 m width^2 / 6) about their long axis; link 3 0.012 / 0.0015 kg m^2.
    All satisfy the triangle inequality of a rigid body.
  * Joint velocity limits (unused by the guidance): 2 rad/s.
  Table 2 values: links 1-2 2.9 kg, 0.0364 kg m^2 about the normal, 0.38 m axis to axis; link 3 with
  gripper 1.128 kg, 0.012 kg m^2, 0.18 m axis to hand (Link_EE); joint limits +-90 deg; motor torques
  +-1.8 N m (+-2.5 N m for Joint_3).
-->
<robot name="fss_3dof">
  <link name="FSS_Base">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="13.0"/>
      <inertia ixx="0.28" ixy="0" ixz="0" iyy="0.25" iyz="0" izz="0.25"/>
    </inertial>
    <visual><geometry><box size="0.35 0.27 0.27"/></geometry></visual>
    <collision><geometry><box size="0.35 0.27 0.27"/></geometry></collision>
  </link>

  <joint name="Joint_1" type="revolute">
    <parent link="FSS_Base"/>
    <child link="Link_1"/>
    <origin xyz="0 0 0.135" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.5707963267948966" upper="1.5707963267948966" effort="1.8" velocity="2.0"/>
  </joint>
  <link name="Link_1">
    <inertial>
      <origin xyz="0 0 0.19" rpy="0 0 0"/>
      <mass value="2.9"/>
      <inertia ixx="0.0364" ixy="0" ixz="0" iyy="0.0364" iyz="0" izz="0.0031"/>
    </inertial>
    <visual><origin xyz="0 0 0.19" rpy="0 0 0"/><geometry><box size="0.08 0.08 0.38"/></geometry></visual>
  </link>

  <joint name="Joint_2" type="revolute">
    <parent link="Link_1"/>
    <child link="Link_2"/>
    <origin xyz="0 0 0.38" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.5707963267948966" upper="1.5707963267948966" effort="1.8" velocity="2.0"/>
  </joint>
  <link name="Link_2">
    <inertial>
      <origin xyz="0 0 0.19" rpy="0 0 0"/>
      <mass value="2.9"/>
      <inertia ixx="0.0364" ixy="0" ixz="0" iyy="0.0364" iyz="0" izz="0.0031"/>
    </inertial>
    <visual><origin xyz="0 0 0.19" rpy="0 0 0"/><geometry><box size="0.08 0.08 0.38"/></geometry></visual>
  </link>

  <joint name="Joint_3" type="revolute">
    <parent link="Link_2"/>
    <child link="Link_3"/>
    <origin xyz="0 0 0.38" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.5707963267948966" upper="1.5707963267948966" effort="2.5" velocity="2.0"/>
  </joint>
  <link name="Link_3">
    <inertial>
      <origin xyz="0 0 0.09" rpy="0 0 0"/>
      <mass value="1.128"/>
      <inertia ixx="0.012" ixy="0" ixz="0" iyy="0.012" iyz="0" izz="0.0015"/>
    </inertial>
    <visual><origin xyz="0 0 0.09" rpy="0 0 0"/><geometry><box size="0.08 0.08 0.18"/></geometry></visual>
  </link>

  <joint name="Joint_EE" type="fixed">
    <parent link="Link_3"/>
    <child link="Link_EE"/>
    <origin xyz="0 0 0.18" rpy="0 0 0"/>
  </joint>
  <link name="Link_EE"/>
</robot>
