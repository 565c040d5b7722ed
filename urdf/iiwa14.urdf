<?xml version="1.0"?>
<!--
  KUKA LBR iiwa 14 R820, as linkavoid uses it. Where every number comes from: urdf/NOTES.md.

  - Kinematic chain (joint origins, axes, zero configuration): the same frames as PyBullet's
    pybullet_data/kuka_iiwa/model.urdf (itself from the lbr_iiwa / iiwa_stack descriptions), so
    that one q gives the same link frames in both; lengths agree with KUKA's drawing
    (0.36 m base to A2, 0.42 m A2 to A4, 0.40 m A4 to A6, 0.126 m A6 to the flange).
  - Joint limits: KUKA's data sheet for the LBR iiwa 14 R820, converted to rad and rad/s.
  - Collision geometry: capsules enclosing the link meshes of PyBullet's model with a 5 mm
    margin, fitted by tools/fit_iiwa_envelope.py.
  - Inertial entries: copied from PyBullet's model (they are needed to load it in PyBullet;
    linkavoid itself does not use them).
  - iiwa_link_ee: a frame at the flange, 0.045 m beyond iiwa_link_7 along its z axis.
-->
<robot name="iiwa14">
  <link name="iiwa_link_0">
    <inertial>
      <origin xyz="-0.1 0 0.07" rpy="0 0 0"/>
      <mass value="0.0"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.06" iyz="0" izz="0.03"/>
    </inertial>
    <collision>
      <origin xyz="-0.0188 0.0012 0.0616" rpy="0 1.8465 -0.0658"/>
      <geometry><capsule radius="0.1388" length="0.039"/></geometry>
    </collision>
  </link>
  <!-- A1: +-170 deg, 85 deg/s, 320 N m -->
  <joint name="iiwa_joint_1" type="revolute">
    <parent link="iiwa_link_0"/>
    <child link="iiwa_link_1"/>
    <origin xyz="0 0 0.1575" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="1.4835298641951802" effort="320"/>
  </joint>
  <link name="iiwa_link_1">
    <inertial>
      <origin xyz="0 -0.03 0.12" rpy="0 0 0"/>
      <mass value="4"/>
      <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.09" iyz="0" izz="0.02"/>
    </inertial>
    <collision>
      <origin xyz="0.0001 -0.0154 0.1163" rpy="0 0.1708 -1.576"/>
      <geometry><capsule radius="0.0958" length="0.1772"/></geometry>
    </collision>
  </link>
  <!-- A2: +-120 deg, 85 deg/s, 320 N m -->
  <joint name="iiwa_joint_2" type="revolute">
    <parent link="iiwa_link_1"/>
    <child link="iiwa_link_2"/>
    <origin xyz="0 0 0.2025" rpy="1.5707963267948966 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="1.4835298641951802" effort="320"/>
  </joint>
  <link name="iiwa_link_2">
    <inertial>
      <origin xyz="0.0003 0.059 0.042" rpy="0 0 0"/>
      <mass value="4"/>
      <inertia ixx="0.05" ixy="0" ixz="0" iyy="0.018" iyz="0" izz="0.044"/>
    </inertial>
    <collision>
      <origin xyz="0.0008 0.0696 0.0199" rpy="0 1.2991 -1.5752"/>
      <geometry><capsule radius="0.0992" length="0.1476"/></geometry>
    </collision>
  </link>
  <!-- A3: +-170 deg, 100 deg/s, 176 N m -->
  <joint name="iiwa_joint_3" type="revolute">
    <parent link="iiwa_link_2"/>
    <child link="iiwa_link_3"/>
    <origin xyz="0 0.2045 0" rpy="1.5707963267948966 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="1.7453292519943295" effort="176"/>
  </joint>
  <link name="iiwa_link_3">
    <inertial>
      <origin xyz="0 0.03 0.13" rpy="0 0 0"/>
      <mass value="3"/>
      <inertia ixx="0.08" ixy="0" ixz="0" iyy="0.075" iyz="0" izz="0.01"/>
    </inertial>
    <collision>
      <origin xyz="0 0.0202 0.128" rpy="0 2.918 -1.5715"/>
      <geometry><capsule radius="0.0838" length="0.182"/></geometry>
    </collision>
  </link>
  <!-- A4: +-120 deg, 75 deg/s, 176 N m -->
  <joint name="iiwa_joint_4" type="revolute">
    <parent link="iiwa_link_3"/>
    <child link="iiwa_link_4"/>
    <origin xyz="0 0 0.2155" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="1.3089969389957472" effort="176"/>
  </joint>
  <link name="iiwa_link_4">
    <inertial>
      <origin xyz="0 0.067 0.034" rpy="0 0 0"/>
      <mass value="2.7"/>
      <inertia ixx="0.03" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.029"/>
    </inertial>
    <collision>
      <origin xyz="-0.0004 0.0721 0.0209" rpy="0 1.3035 -1.5679"/>
      <geometry><capsule radius="0.0848" length="0.1514"/></geometry>
    </collision>
  </link>
  <!-- A5: +-170 deg, 130 deg/s, 110 N m -->
  <joint name="iiwa_joint_5" type="revolute">
    <parent link="iiwa_link_4"/>
    <child link="iiwa_link_5"/>
    <origin xyz="0 0.1845 0" rpy="-1.5707963267948966 3.141592653589793 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9670597283903604" upper="2.9670597283903604" velocity="2.2689280275926285" effort="110"/>
  </joint>
  <link name="iiwa_link_5">
    <inertial>
      <origin xyz="0.0001 0.021 0.076" rpy="0 0 0"/>
      <mass value="1.7"/>
      <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.018" iyz="0" izz="0.005"/>
    </inertial>
    <collision>
      <origin xyz="-0.0004 0.025 0.1098" rpy="0 0.2772 1.5833"/>
      <geometry><capsule radius="0.0767" length="0.1852"/></geometry>
    </collision>
  </link>
  <!-- A6: +-120 deg, 135 deg/s, 40 N m -->
  <joint name="iiwa_joint_6" type="revolute">
    <parent link="iiwa_link_5"/>
    <child link="iiwa_link_6"/>
    <origin xyz="0 0 0.2155" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.0943951023931953" upper="2.0943951023931953" velocity="2.356194490192345" effort="40"/>
  </joint>
  <link name="iiwa_link_6">
    <inertial>
      <origin xyz="0 0.0006 0.0004" rpy="0 0 0"/>
      <mass value="1.8"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.0036" iyz="0" izz="0.0047"/>
    </inertial>
    <collision>
      <origin xyz="0 0.0037 0.0007" rpy="0 1.6467 1.5861"/>
      <geometry><capsule radius="0.0853" length="0.0336"/></geometry>
    </collision>
  </link>
  <!-- A7: +-175 deg, 135 deg/s, 40 N m -->
  <joint name="iiwa_joint_7" type="revolute">
    <parent link="iiwa_link_6"/>
    <child link="iiwa_link_7"/>
    <origin xyz="0 0.081 0" rpy="-1.5707963267948966 3.141592653589793 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0543261909900767" upper="3.0543261909900767" velocity="2.356194490192345" effort="40"/>
  </joint>
  <link name="iiwa_link_7">
    <inertial>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.001"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.0064" rpy="0 1.2755 -1.2838"/>
      <geometry><capsule radius="0.0575" length="0.0002"/></geometry>
    </collision>
  </link>

  <!-- The tool frame at the flange (iiwa_stack's iiwa_link_ee): 0.045 m along link 7's z. -->
  <joint name="iiwa_joint_ee" type="fixed">
    <parent link="iiwa_link_7"/>
    <child link="iiwa_link_ee"/>
    <origin xyz="0 0 0.045" rpy="0 0 0"/>
  </joint>
  <link name="iiwa_link_ee">
    <!-- A frame, not a body: a negligible inertia so that PyBullet does not invent one. -->
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.001"/>
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/>
    </inertial>
  </link>
</robot>
