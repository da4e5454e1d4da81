<?xml version="1.0"?>
<!--
  SCARA robot of the seed paper (Dianat et al., "Enhanced Joint Coordinate Space Estimation for
  Precise Position Control of SCARA Robot under Parametric Uncertainty", 2025), Table 1:
  link 1 = 0.45 m, joint 1 in [-pi/2, pi/2]; link 2 = 0.40 m, joint 2 in [-3pi/4, 3pi/4];
  then the prismatic quill along z. The column height (0.40 m) and the tool length (0.05 m) are not
  in the paper, which only models the x-y plane; they are chosen to be realistic.
  Units: metres and radians. Inertias are placeholders (kinematics only).
-->
<robot name="scara">
  <link name="base_link"/>
  <link name="link1"/>
  <link name="link2"/>
  <link name="quill"/>
  <link name="tool"/>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0.4" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5707963267948966" upper="1.5707963267948966" effort="100" velocity="3"/>
  </joint>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.45 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.356194490192345" upper="2.356194490192345" effort="100" velocity="3"/>
  </joint>

  <joint name="joint3" type="prismatic">
    <parent link="link2"/>
    <child link="quill"/>
    <origin xyz="0.40 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.2" upper="0.0" effort="100" velocity="0.5"/>
  </joint>

  <joint name="tool_joint" type="fixed">
    <parent link="quill"/>
    <child link="tool"/>
    <origin xyz="0 0 -0.05" rpy="0 0 0"/>
  </joint>
</robot>
