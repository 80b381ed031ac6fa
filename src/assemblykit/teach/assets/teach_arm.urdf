<?xml version="1.0"?>
<!--
  teach_arm: the 6R teaching arm of seed 004 (Z-X-Z-X-Z-X joint axes, CubeMars AK motors).

  The paper's Tables 1-2 (link lengths, ranges of motion) are not in the text we have; the
  numbers below are assemblykit's choice, sized for a desktop arm that reaches a template on
  the control-box lid at ~0.30 m in front of the base with the nozzle pointing down:
    base -> J1 0.080 m, J1 -> J2 0.070 m (shoulder height 0.150 m),
    upper arm J2 -> J4 0.240 m (J3 roll at its middle), forearm J4 -> J6 0.200 m (J5 roll at
    its middle), J6 -> nozzle tip (tcp) 0.120 m.  Zero configuration: arm straight up.
  Motors: J1-J2 AK80-64 (64:1), J3-J4 AK70-10 (10:1), J5-J6 AK60-6 (6:1); link masses
  include the motor housed at the link's distal end (AK80-64 0.85 kg, AK70-10 0.52 kg,
  AK60-6 0.36 kg) plus printed PLA brackets.
  tcp frame: rotated by pi about x from link6, so with the nozzle pointing down the tcp z axis
  points up and roll = pitch = 0 (no +-pi wrap in the recorded angles).
  The <mujoco> element is MuJoCo's URDF extension (ROS tools ignore it): keep the fixed tcp
  link as its own body instead of fusing it into link6.
-->
<robot name="teach_arm">
  <mujoco>
    <compiler fusestatic="false" discardvisual="true" balanceinertia="true"/>
  </mujoco>

  <link name="base_link">
    <inertial><origin xyz="0 0 0.04"/><mass value="2.0"/>
      <inertia ixx="0.006" iyy="0.006" izz="0.008" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.04"/><geometry><cylinder radius="0.07" length="0.08"/></geometry></visual>
  </link>
  <link name="link1">
    <inertial><origin xyz="0 0 0.04"/><mass value="1.05"/>
      <inertia ixx="0.0016" iyy="0.0016" izz="0.0012" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.035"/><geometry><cylinder radius="0.05" length="0.07"/></geometry></visual>
  </link>
  <link name="link2">
    <inertial><origin xyz="0 0 0.07"/><mass value="0.75"/>
      <inertia ixx="0.0014" iyy="0.0014" izz="0.0004" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.06"/><geometry><cylinder radius="0.035" length="0.12"/></geometry></visual>
  </link>
  <link name="link3">
    <inertial><origin xyz="0 0 0.08"/><mass value="0.70"/>
      <inertia ixx="0.0013" iyy="0.0013" izz="0.0004" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.06"/><geometry><cylinder radius="0.035" length="0.12"/></geometry></visual>
  </link>
  <link name="link4">
    <inertial><origin xyz="0 0 0.06"/><mass value="0.50"/>
      <inertia ixx="0.0006" iyy="0.0006" izz="0.0002" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.05"/><geometry><cylinder radius="0.03" length="0.10"/></geometry></visual>
  </link>
  <link name="link5">
    <inertial><origin xyz="0 0 0.07"/><mass value="0.45"/>
      <inertia ixx="0.0005" iyy="0.0005" izz="0.0002" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.05"/><geometry><cylinder radius="0.03" length="0.10"/></geometry></visual>
  </link>
  <link name="link6">
    <inertial><origin xyz="0 0 0.05"/><mass value="0.15"/>
      <inertia ixx="0.0001" iyy="0.0001" izz="0.00003" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.06"/><geometry><cylinder radius="0.012" length="0.12"/></geometry></visual>
  </link>
  <link name="tcp"/>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/><child link="link1"/>
    <origin xyz="0 0 0.080" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9671" upper="2.9671" effort="48" velocity="0.96"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0.070" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-1.7453" upper="1.7453" effort="48" velocity="0.96"/>
    <dynamics damping="0.5" friction="0.0"/>
  </joint>
  <joint name="joint3" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="0 0 0.120" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9671" upper="2.9671" effort="8.3" velocity="3.9"/>
    <dynamics damping="0.1" friction="0.0"/>
  </joint>
  <joint name="joint4" type="revolute">
    <parent link="link3"/><child link="link4"/>
    <origin xyz="0 0 0.120" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-2.3562" upper="2.3562" effort="8.3" velocity="3.9"/>
    <dynamics damping="0.1" friction="0.0"/>
  </joint>
  <joint name="joint5" type="revolute">
    <parent link="link4"/><child link="link5"/>
    <origin xyz="0 0 0.100" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9671" upper="2.9671" effort="3.0" velocity="4.8"/>
    <dynamics damping="0.05" friction="0.0"/>
  </joint>
  <joint name="joint6" type="revolute">
    <parent link="link5"/><child link="link6"/>
    <origin xyz="0 0 0.100" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-2.0944" upper="2.0944" effort="3.0" velocity="4.8"/>
    <dynamics damping="0.05" friction="0.0"/>
  </joint>
  <joint name="tcp_joint" type="fixed">
    <parent link="link6"/><child link="tcp"/>
    <origin xyz="0 0 0.120" rpy="3.14159265358979 0 0"/>
  </joint>
</robot>
