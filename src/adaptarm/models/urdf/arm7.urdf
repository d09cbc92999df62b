<?xml version="1.0"?>
<!-- A synthetic seven-joint arm (not a specific robot; its geometry resembles a 7-DoF research arm):
     alternating joint frames, one unaligned axis, off-axis centres of mass and products of
     inertia, so that every term of the dynamics is exercised. -->
<robot name="arm7">
  <link name="base"/>
  <link name="link1">
    <inertial><origin xyz="0.0125 0.0397 0.0276" rpy="0 0 0"/><mass value="4.0"/>
      <inertia ixx="0.15737" ixy="-0.004207" ixz="0.002732" iyy="0.14988" iyz="0.002526" izz="0.09254"/></inertial>
  </link>
  <link name="link2">
    <inertial><origin xyz="-0.0032 -0.0197 -0.0222" rpy="0 0 0"/><mass value="3.5"/>
      <inertia ixx="0.11809" ixy="0.000426" ixz="0.003944" iyy="0.10145" iyz="0.002330" izz="0.09625"/></inertial>
  </link>
  <link name="link3">
    <inertial><origin xyz="0.0122 0.0489 -0.0285" rpy="0 0 0"/><mass value="3.0"/>
      <inertia ixx="0.07924" ixy="-0.001699" ixz="0.000054" iyy="0.04531" iyz="-0.000124" izz="0.08796"/></inertial>
  </link>
  <link name="link4">
    <inertial><origin xyz="0.0417 0.0129 0.0014" rpy="0 0 0"/><mass value="2.5"/>
      <inertia ixx="0.04121" ixy="-0.000814" ixz="0.000508" iyy="0.05679" iyz="-0.000793" izz="0.07152"/></inertial>
  </link>
  <link name="link5">
    <inertial><origin xyz="-0.0130 -0.0496 0.0330" rpy="0 0 0"/><mass value="1.8"/>
      <inertia ixx="0.06966" ixy="0.000031" ixz="0.001107" iyy="0.06457" iyz="0.000446" izz="0.03699"/></inertial>
  </link>
  <link name="link6">
    <inertial><origin xyz="0.0242 -0.0409 0.0041" rpy="0 0 0"/><mass value="1.2"/>
      <inertia ixx="0.04898" ixy="0.000331" ixz="-0.001484" iyy="0.03807" iyz="-0.000378" izz="0.05337"/></inertial>
  </link>
  <link name="link7">
    <inertial><origin xyz="-0.0177 -0.0350 0.0316" rpy="0 0 0"/><mass value="0.6"/>
      <inertia ixx="0.02953" ixy="0.000183" ixz="0.000240" iyy="0.02054" iyz="0.000307" izz="0.02637"/></inertial>
  </link>
  <joint name="joint1" type="revolute"><parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0.33" rpy="0 0 0"/><axis xyz="0 0 1"/><limit lower="-2.8" upper="2.8" effort="80" velocity="2.5"/></joint>
  <joint name="joint2" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0" rpy="-1.5708 0 0"/><axis xyz="0 0 1"/><limit lower="-2.8" upper="2.8" effort="80" velocity="2.5"/></joint>
  <joint name="joint3" type="revolute"><parent link="link2"/><child link="link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5708 0 0"/><axis xyz="0 0 1"/><limit lower="-2.8" upper="2.8" effort="80" velocity="2.5"/></joint>
  <joint name="joint4" type="revolute"><parent link="link3"/><child link="link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5708 0 0"/><axis xyz="0 0.6 0.8"/><limit lower="-2.8" upper="2.8" effort="80" velocity="2.5"/></joint>
  <joint name="joint5" type="revolute"><parent link="link4"/><child link="link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5708 0 0"/><axis xyz="0 0 1"/><limit lower="-2.8" upper="2.8" effort="80" velocity="2.5"/></joint>
  <joint name="joint6" type="revolute"><parent link="link5"/><child link="link6"/>
    <origin xyz="0 0 0" rpy="1.5708 0 0"/><axis xyz="0 0 1"/><limit lower="-2.8" upper="2.8" effort="80" velocity="2.5"/></joint>
  <joint name="joint7" type="revolute"><parent link="link6"/><child link="link7"/>
    <origin xyz="0.088 0 0" rpy="1.5708 0 0"/><axis xyz="0 0 1"/><limit lower="-2.8" upper="2.8" effort="80" velocity="2.5"/></joint>
</robot>
