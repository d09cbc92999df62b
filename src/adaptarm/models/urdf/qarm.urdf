<?xml version="1.0"?>
<!-- Quanser QArm (../shared/reference/qarm.md): the four revolute joints of adaptarm's first-principles
     model (adaptarm.models.qarm), whose joint angles are the hardware's phi (home = 0).  Each joint
     frame is the previous DH frame turned by the joint's DH offset (0, beta - pi/2, -beta, 0), beta =
     atan2(0.05, 0.35); each link's centre of mass and principal inertias [DP] sit in its DH frame.
     Friction [SL] as <dynamics>: damping = viscous [N m s/rad], friction = Coulomb [N m].  Limits [UM].
     Generated from the figures of adaptarm.models.qarm; tests/test_urdf.py checks the two agree.
     Link 1 turns only about its own axis, so [DP] gives only that moment (iyy); its other two are set
     to iyy / 2 (a flat disc), the least that satisfies the triangle inequality every body's principal
     moments obey, and they play no part in the dynamics (the test above shows it). -->
<robot name="qarm">
  <link name="base_link"/>
  <link name="link1">
    <inertial><origin xyz="0 0 0.10010000000000002" rpy="-1.5707963267948966 0 0"/><mass value="0.79059999999999997"/>
      <inertia ixx="0.00074450000000000005" ixy="0" ixz="0" iyy="0.0014890000000000001" iyz="0" izz="0.00074450000000000005"/></inertial>
  </link>
  <link name="link2">
    <inertial><origin xyz="0.24645339059327373 0 0" rpy="0 0 0"/><mass value="0.45910000000000001"/>
      <inertia ixx="0.00019220000000000001" ixy="0" ixz="0" iyy="0.0096100000000000005" iyz="0" izz="0.0096100000000000005"/></inertial>
  </link>
  <link name="link3">
    <inertial><origin xyz="0 0.15609999999999999 0" rpy="-1.5707963267948966 0 0"/><mass value="0.26900000000000002"/>
      <inertia ixx="0.0020690000000000001" ixy="0" ixz="0" iyy="0.0020690000000000001" iyz="0" izz="0.00026790000000000001"/></inertial>
  </link>
  <link name="link4">
    <inertial><origin xyz="0 0 0.30020000000000002" rpy="0 0 0"/><mass value="0.25700000000000001"/>
      <inertia ixx="0.0011199999999999999" ixy="0" ixz="0" iyy="0.0011199999999999999" iyz="0" izz="0.00065280000000000004"/></inertial>
  </link>
  <joint name="base" type="revolute"><parent link="base_link"/><child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" effort="20" velocity="3"/><dynamics damping="0.21190000000000001" friction="0.083799999999999999"/></joint>
  <joint name="shoulder" type="revolute"><parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0.14000000000000001" rpy="-1.5707963267948959 -1.4288992721907325 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.4835298641951802" upper="1.4835298641951802" effort="20" velocity="3"/><dynamics damping="0.045699999999999998" friction="0.67010000000000003"/></joint>
  <joint name="elbow" type="revolute"><parent link="link2"/><child link="link3"/>
    <origin xyz="0.35355339059327373 0 0" rpy="0 0 -0.14189705460416402"/><axis xyz="0 0 1"/>
    <limit lower="-1.6580627893946132" upper="1.3089969389957472" effort="20" velocity="3"/><dynamics damping="0.001" friction="0.61560000000000004"/></joint>
  <joint name="wrist" type="revolute"><parent link="link3"/><child link="link4"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.7925268031909272" upper="2.7925268031909272" effort="20" velocity="3"/><dynamics damping="0.0080000000000000002" friction="0.0275"/></joint>
</robot>
