<?xml version="1.0"?>
<!--
  The two-link arm of Section 4 of the paper (L1 = L2 = 3.0), four joint angles.

  The paper's forward kinematics is
      r = L1 d(theta1, theta2) + L2 d(theta1 + theta3, theta2 + theta4),
      d(el, az) = [cos(el) cos(az), cos(el) sin(az), sin(el)],
  i.e. theta1 / theta2 are the elevation / azimuth of link 1 and theta1+theta3 /
  theta2+theta4 are the elevation / azimuth of link 2, both measured in the WORLD
  frame (azimuth about the world vertical z).  (The paper prints sin(theta1+theta2)
  in z; only sin(theta1+theta3) reproduces its start point r = [2.59, 3.14, 4.10]
  from Theta0 = [30, 45, 30, 15] deg.)

  A serial chain with fixed joint axes cannot express "azimuth of link 2 about the
  world vertical" directly, because the elevation of link 1 tilts every later axis.
  Two mimic joints undo and redo that tilt:

    base -> az1 (theta2, about z) -> el1 (theta1, about -y) -> link1 (L1 along x)
         -> unelevate (mimic el1, multiplier -1, about -y)    link 2's frame is level again
         -> az2 (theta4, about z = world vertical)
         -> reelevate (mimic el1, multiplier +1, about -y)
         -> el2 (theta3, about -y) -> link2 (L2 along x) -> tip

  A rotation by +a about -y lifts the x axis to [cos a, 0, sin a], so elevation is
  positive upwards as in the paper.  Pinocchio must load this file with mimic joints
  enabled: pinocchio.buildModelFromUrdf(path, mimic=True).  The independent joint
  angles are then az1, el1, az2, el2 = theta2, theta1, theta4, theta3; models.load_arm
  reorders them to the paper's (theta1, theta2, theta3, theta4).

  Joint limits are not given by the paper; +-pi is used for every angle.  Masses and
  inertias are placeholders (kinematics only).
-->
<robot name="paper_arm">
  <link name="base"/>
  <link name="shoulder_azimuth_link">
    <inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="link1">
    <inertial><origin xyz="1.5 0 0"/><mass value="1.0"/><inertia ixx="1e-3" ixy="0" ixz="0" iyy="0.75" iyz="0" izz="0.75"/></inertial>
  </link>
  <link name="elbow_level_link">
    <inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="elbow_azimuth_link">
    <inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="elbow_relevel_link">
    <inertial><mass value="0.1"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/></inertial>
  </link>
  <link name="link2">
    <inertial><origin xyz="1.5 0 0"/><mass value="1.0"/><inertia ixx="1e-3" ixy="0" ixz="0" iyy="0.75" iyz="0" izz="0.75"/></inertial>
  </link>
  <link name="tip"/>

  <!-- theta2: azimuth of link 1 about the world vertical -->
  <joint name="az1" type="revolute">
    <parent link="base"/><child link="shoulder_azimuth_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="100" velocity="10"/>
  </joint>
  <!-- theta1: elevation of link 1 -->
  <joint name="el1" type="revolute">
    <parent link="shoulder_azimuth_link"/><child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="100" velocity="10"/>
  </joint>
  <!-- undo link 1's elevation at the elbow: -theta1 about -y, after L1 along x -->
  <joint name="unelevate" type="revolute">
    <parent link="link1"/><child link="elbow_level_link"/>
    <origin xyz="3.0 0 0" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="100" velocity="10"/>
    <mimic joint="el1" multiplier="-1" offset="0"/>
  </joint>
  <!-- theta4: azimuth of link 2 relative to link 1, about the (now vertical) z -->
  <joint name="az2" type="revolute">
    <parent link="elbow_level_link"/><child link="elbow_azimuth_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="100" velocity="10"/>
  </joint>
  <!-- redo link 1's elevation: +theta1 about -y -->
  <joint name="reelevate" type="revolute">
    <parent link="elbow_azimuth_link"/><child link="elbow_relevel_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="100" velocity="10"/>
    <mimic joint="el1" multiplier="1" offset="0"/>
  </joint>
  <!-- theta3: elevation of link 2 relative to link 1 -->
  <joint name="el2" type="revolute">
    <parent link="elbow_relevel_link"/><child link="link2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 -1 0"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="100" velocity="10"/>
  </joint>
  <joint name="tip_fixed" type="fixed">
    <parent link="link2"/><child link="tip"/>
    <origin xyz="3.0 0 0" rpy="0 0 0"/>
  </joint>
</robot>
