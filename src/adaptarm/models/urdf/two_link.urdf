<?xml version="1.0"?>
<!-- The two-link arm of thesis chapter 4 (the IMI direct-drive arm in a horizontal plane: joints about
     the vertical, so gravity exerts no torque), with physical link data chosen to give exactly its
     lumped parameters p1 = 3.473, p2 = 0.193, p3 = 0.242 kg m^2 and viscous friction fd1 = 5.3,
     fd2 = 1.1 N m s: l1 = 0.359 m; link 1: m1 = 2.0 kg, centre of mass at 0.1 m; link 2: centre of
     mass at 0.18 m, m2 = p3 / (l1 lc2), I2 = p2 - m2 lc2^2, I1 = p1 - p2 - m2 l1^2 - m1 lc1^2. -->
<robot name="two_link">
  <link name="base"/>
  <link name="link1">
    <inertial><origin xyz="0.1 0 0"/><mass value="2.0"/>
      <inertia ixx="1.3986722222222221" ixy="0" ixz="0" iyy="1.3986722222222221" iyz="0" izz="2.7773444444444442"/></inertial>
  </link>
  <link name="link2">
    <inertial><origin xyz="0.18 0 0"/><mass value="3.7449705973382854"/>
      <inertia ixx="0.036831476323119783" ixy="0" ixz="0" iyy="0.036831476323119783" iyz="0" izz="0.071662952646239564"/></inertial>
  </link>
  <joint name="joint1" type="revolute"><parent link="base"/><child link="link1"/>
    <origin xyz="0 0 0"/><axis xyz="0 0 1"/><limit lower="-3.1416" upper="3.1416" effort="250" velocity="5"/>
    <dynamics damping="5.3" friction="0"/></joint>
  <joint name="joint2" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="0.359 0 0"/><axis xyz="0 0 1"/><limit lower="-3.1416" upper="3.1416" effort="50" velocity="5"/>
    <dynamics damping="1.1" friction="0"/></joint>
</robot>
