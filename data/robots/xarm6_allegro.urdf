<?xml version="1.0"?>
<!--
  xArm6 + dex's Allegro right hand, one file.

  Arm: links and joints of pybullet_data's xarm/xarm6_robot.urdf (UFactory, BSD-3), unchanged
  except that the `world` link, the <transmission> and <gazebo> blocks and comments are removed;
  the root is `link_base`, which is the robot base frame. Mesh filenames keep their ROS form
  package://xarm_description/...: that package is pybullet_data/xarm/xarm_description, and
  stages.sim.robots.xarm_allegro resolves it against the installed pybullet_data at load time, so
  no absolute path is stored here. Known upstream flaw left alone: the inertia tensors of link2
  and link3 violate the triangle inequality, so load without URDF_USE_INERTIA_FROM_FILE.

  Hand: the links and joints of allegro_right.urdf (same directory), verbatim.

  Mount: DexArt's fixed joint link6 -> hand, xyz (0, 0.045, 0.045), rpy (0, -1.57, -1.57). The
  child is the palm frame itself, the root frame of the published Allegro model (finger joints
  at the offsets in allegro_right.urdf); no intermediate hand_base link is added, because with
  the palm frame the numbers already seat the hand squarely on the flange. The rotation maps
  palm +x (the palm face) to link6 +z (the tool axis, out of the flange), palm +y to link6 +x and
  palm +z (the fingers) to link6 +y. The palm box then spans link6 x in [-0.0565, 0.0565],
  y in [-0.050, 0.045] (centred on the flange axis to 2.5 mm) and z in [0.015, 0.056]: the back
  of the palm faces the flange across a 15 mm gap (where a mounting plate sits; not modelled),
  the palm faces away from the arm along the tool axis, and the fingers extend across the
  flange's +y side, at right angles to the tool axis. A translation-only hand_base could not
  change that: the finger direction is set by the rotation alone. -1.57 is kept as DexArt has it
  (0.8 mrad short of pi/2).
-->
<robot name="xarm6_allegro">
  <material name="Black">
    <color rgba="0.0 0.0 0.0 1.0"/>
  </material>
  <material name="Red">
    <color rgba="0.85 0.19  0.21 1.0"/>
  </material>
  <material name="Blue">
    <color rgba="0.28 0.52 0.92 1.0"/>
  </material>
  <material name="Green">
    <color rgba="0.23 0.72 0.32 1.0"/>
  </material>
  <material name="Yellow">
    <color rgba="0.95 0.76 0.05 1.0"/>
  </material>
  <material name="White">
    <color rgba="1.0 1.0 1.0 1.0"/>
  </material>
  <material name="Silver">
    <color rgba="0.753 0.753 0.753 1.0"/>
  </material>
  <link name="link_base">
    <visual>
      <geometry>
        <mesh filename="package://xarm_description/meshes/xarm6/visual/base.stl"/>
      </geometry>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <material name="Blue"/>
    </visual>
    <collision>
      <geometry>
        <mesh filename="package://xarm_description/meshes/xarm6/collision/base_vhacd.obj"/>
      </geometry>
      <origin rpy="0 0 0" xyz="0 0 0"/>
    </collision>
    <inertial>
      <origin rpy="0 0 0" xyz="0.0 0.0 0.09103"/>
      <mass value="2.7"/>
      <inertia ixx="0.00494875" ixy="-3.5E-06" ixz="1.25E-05" iyy="0.00494174" iyz="1.67E-06" izz="0.002219"/>
    </inertial>
  </link>
  <link name="link1">
    <visual>
      <geometry>
        <mesh filename="package://xarm_description/meshes/xarm6/visual/link1.stl"/>
      </geometry>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <material name="Red"/>
    </visual>
    <collision>
      <geometry>
        <mesh filename="package://xarm_description/meshes/xarm6/collision/link1_vhacd.obj"/>
      </geometry>
      <origin rpy="0 0 0" xyz="0 0 0"/>
    </collision>
    <inertial>
      <origin rpy="0 0 0" xyz="-0.002 0.02692 -0.01332"/>
      <mass value="2.16"/>
      <inertia ixx="0.00539427" ixy="1.095E-05" ixz="1.635E-06" iyy="0.0048979" iyz="0.000793" izz="0.00311573"/>
    </inertial>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="link_base"/>
    <child link="link1"/>
    <origin rpy="0 0 0" xyz="0 0 0.267"/>
    <axis xyz="0 0 1"/>
    <limit effort="50.0" lower="-6.28318530718" upper="6.28318530718" velocity="3.14"/>
    <dynamics damping="1.0" friction="1.0"/>
  </joint>
  <link name="link2">
    <visual>
      <geometry>
        <mesh filename="package://xarm_description/meshes/xarm6/visual/link2.stl"/>
      </geometry>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <material name="Yellow"/>
    </visual>
    <collision>
      <geometry>
        <mesh filename="package://xarm_description/meshes/xarm6/collision/link2_vhacd.obj"/>
      </geometry>
      <origin rpy="0 0 0" xyz="0 0 0"/>
    </collision>
    <inertial>
      <origin rpy="0 0 0" xyz="0.03531 -0.21398 0.03386"/>
      <mass value="1.71"/>
      <inertia ixx="0.0248674" ixy="-0.00430651" ixz="-0.00067797" iyy="0.00485548" iyz="0.00457245" izz="0.02387827"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin rpy="-1.5708 0 0" xyz="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="50.0" lower="-2.059" upper="2.0944" velocity="3.14"/>
    <dynamics damping="1.0" friction="1.0"/>
  </joint>
  <link name="link3">
    <visual>
      <geometry>
        <mesh filename="package://xarm_description/meshes/xarm6/visual/link3.stl"/>
      </geometry>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <material name="Blue"/>
    </visual>
    <collision>
      <geometry>
        <mesh filename="package://xarm_description/meshes/xarm6/collision/link3_vhacd.obj"/>
      </geometry>
      <origin rpy="0 0 0" xyz="0 0 0"/>
    </collision>
    <inertial>
      <origin rpy="0 0 0" xyz="0.06781 0.10749 0.01457"/>
      <mass value="1.384"/>
      <inertia ixx="0.0053694" ixy="0.0014185" ixz="-0.00092094" iyy="0.0032423" iyz="-0.00169178" izz="0.00501731"/>
    </inertial>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin rpy="0 0 0" xyz="0.0535 -0.2845 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="32.0" lower="-3.927" upper="0.19198" velocity="3.14"/>
    <dynamics damping="1.0" friction="1.0"/>
  </joint>
  <link name="link4">
    <visual>
      <geometry>
        <mesh filename="package://xarm_description/meshes/xarm6/visual/link4.stl"/>
      </geometry>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <material name="Green"/>
    </visual>
    <collision>
      <geometry>
        <mesh filename="package://xarm_description/meshes/xarm6/collision/link4_vhacd.obj"/>
      </geometry>
      <origin rpy="0 0 0" xyz="0 0 0"/>
    </collision>
    <inertial>
      <origin rpy="0 0 0" xyz="-0.00021 0.02578 -0.02538"/>
      <mass value="1.115"/>
      <inertia ixx="0.00439263" ixy="5.028E-05" ixz="1.374E-05" iyy="0.0040077" iyz="0.00045338" izz="0.00110321"/>
    </inertial>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin rpy="-1.5708 0 0" xyz="0.0775 0.3425 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="32.0" lower="-6.28318530718" upper="6.28318530718" velocity="3.14"/>
    <dynamics damping="1.0" friction="1.0"/>
  </joint>
  <link name="link5">
    <visual>
      <geometry>
        <mesh filename="package://xarm_description/meshes/xarm6/visual/link5.stl"/>
      </geometry>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <material name="Red"/>
    </visual>
    <collision>
      <geometry>
        <mesh filename="package://xarm_description/meshes/xarm6/collision/link5_vhacd.obj"/>
      </geometry>
      <origin rpy="0 0 0" xyz="0 0 0"/>
    </collision>
    <inertial>
      <origin rpy="0 0 0" xyz="0.05428 0.01781 0.00543"/>
      <mass value="1.275"/>
      <inertia ixx="0.001202758" ixy="0.000492428" ixz="-0.00039147" iyy="0.0022876" iyz="-1.235E-04" izz="0.0026866"/>
    </inertial>
  </link>
  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin rpy="1.5708 0 0" xyz="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="32.0" lower="-1.69297" upper="3.14159265359" velocity="3.14"/>
    <dynamics damping="1.0" friction="1.0"/>
  </joint>
  <link name="link6">
    <visual>
      <geometry>
        <mesh filename="package://xarm_description/meshes/xarm6/visual/link6.stl"/>
      </geometry>
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <material name="Silver"/>
    </visual>
    <collision>
      <geometry>
        <mesh filename="package://xarm_description/meshes/xarm6/collision/link6_vhacd.obj"/>
      </geometry>
      <origin rpy="0 0 0" xyz="0 0 0"/>
    </collision>
    <inertial>
      <origin rpy="0 0 0" xyz="0 0.00064 -0.00952"/>
      <mass value="0.1096"/>
      <inertia ixx="4.5293E-05" ixy="0" ixz="0" iyy="4.8111E-05" iyz="0" izz="7.9715E-05"/>
    </inertial>
  </link>
  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin rpy="-1.5708 0 0" xyz="0.076 0.097 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="20.0" lower="-6.28318530718" upper="6.28318530718" velocity="3.14"/>
    <dynamics damping="1.0" friction="1.0"/>
  </joint>
  <material name="allegro_black">
    <color rgba="0.2 0.2 0.2 1"/>
  </material>
  <material name="allegro_white">
    <color rgba="0.9 0.9 0.9 1"/>
  </material>
  <joint name="hand_mount" type="fixed">
    <parent link="link6"/>
    <child link="palm"/>
    <origin xyz="0 0.045 0.045" rpy="0 -1.57 -1.57"/>
  </joint>
  <link name="palm">
    <inertial>
      <origin xyz="-0.0093 0 -0.0475" rpy="0 0 0"/>
      <mass value="0.415"/>
      <inertia ixx="0.0007537" ixy="0" ixz="0" iyy="0.0003697" iyz="0" izz="0.0004992"/>
    </inertial>
    <visual>
      <origin xyz="-0.0093 0 -0.0475" rpy="0 0 0"/>
      <geometry>
        <box size="0.0408 0.113 0.095"/>
      </geometry>
      <material name="allegro_black"/>
    </visual>
    <collision>
      <origin xyz="-0.0093 0 -0.0475" rpy="0 0 0"/>
      <geometry>
        <box size="0.0408 0.113 0.095"/>
      </geometry>
    </collision>
  </link>
  <link name="ff_base">
    <inertial>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <mass value="0.012"/>
      <inertia ixx="1.025e-06" ixy="0" ixz="0" iyy="6.531e-07" iyz="0" izz="1.14e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.0164"/>
      </geometry>
      <material name="allegro_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.0164"/>
      </geometry>
    </collision>
  </link>
  <joint name="ff_j0" type="revolute">
    <parent link="palm"/>
    <child link="ff_base"/>
    <origin xyz="0 0.0435 -0.001542" rpy="-0.087267 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.47" upper="0.47" effort="0.7" velocity="6.28"/>
  </joint>
  <link name="ff_proximal">
    <inertial>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <mass value="0.065"/>
      <inertia ixx="1.989e-05" ixy="0" ixz="0" iyy="1.788e-05" iyz="0" izz="6.177e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.054"/>
      </geometry>
      <material name="allegro_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.054"/>
      </geometry>
    </collision>
  </link>
  <joint name="ff_j1" type="revolute">
    <parent link="ff_base"/>
    <child link="ff_proximal"/>
    <origin xyz="0 0 0.0164" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.196" upper="1.61" effort="0.7" velocity="6.28"/>
  </joint>
  <link name="ff_medial">
    <inertial>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <mass value="0.036"/>
      <inertia ixx="6.692e-06" ixy="0" ixz="0" iyy="5.576e-06" iyz="0" izz="3.421e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.0384"/>
      </geometry>
      <material name="allegro_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.0384"/>
      </geometry>
    </collision>
  </link>
  <joint name="ff_j2" type="revolute">
    <parent link="ff_proximal"/>
    <child link="ff_medial"/>
    <origin xyz="0 0 0.054" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.174" upper="1.709" effort="0.7" velocity="6.28"/>
  </joint>
  <link name="ff_distal">
    <inertial>
      <origin xyz="0 0 0.014926" rpy="0 0 0"/>
      <mass value="0.027"/>
      <inertia ixx="4.131e-06" ixy="0" ixz="0" iyy="3.821e-06" iyz="0" izz="2.066e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.008" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.016"/>
      </geometry>
      <material name="allegro_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.008" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.016"/>
      </geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.019" rpy="0 0 0"/>
      <geometry>
        <capsule radius="0.012" length="0.02"/>
      </geometry>
      <material name="allegro_white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.019" rpy="0 0 0"/>
      <geometry>
        <capsule radius="0.012" length="0.02"/>
      </geometry>
    </collision>
  </link>
  <joint name="ff_j3" type="revolute">
    <parent link="ff_medial"/>
    <child link="ff_distal"/>
    <origin xyz="0 0 0.0384" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.227" upper="1.618" effort="0.7" velocity="6.28"/>
  </joint>
  <link name="ff_tip">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="ff_tip_joint" type="fixed">
    <parent link="ff_distal"/>
    <child link="ff_tip"/>
    <origin xyz="0 0 0.0267" rpy="0 0 0"/>
  </joint>
  <link name="mf_base">
    <inertial>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <mass value="0.012"/>
      <inertia ixx="1.025e-06" ixy="0" ixz="0" iyy="6.531e-07" iyz="0" izz="1.14e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.0164"/>
      </geometry>
      <material name="allegro_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.0164"/>
      </geometry>
    </collision>
  </link>
  <joint name="mf_j0" type="revolute">
    <parent link="palm"/>
    <child link="mf_base"/>
    <origin xyz="0 0 0.0007" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.47" upper="0.47" effort="0.7" velocity="6.28"/>
  </joint>
  <link name="mf_proximal">
    <inertial>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <mass value="0.065"/>
      <inertia ixx="1.989e-05" ixy="0" ixz="0" iyy="1.788e-05" iyz="0" izz="6.177e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.054"/>
      </geometry>
      <material name="allegro_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.054"/>
      </geometry>
    </collision>
  </link>
  <joint name="mf_j1" type="revolute">
    <parent link="mf_base"/>
    <child link="mf_proximal"/>
    <origin xyz="0 0 0.0164" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.196" upper="1.61" effort="0.7" velocity="6.28"/>
  </joint>
  <link name="mf_medial">
    <inertial>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <mass value="0.036"/>
      <inertia ixx="6.692e-06" ixy="0" ixz="0" iyy="5.576e-06" iyz="0" izz="3.421e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.0384"/>
      </geometry>
      <material name="allegro_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.0384"/>
      </geometry>
    </collision>
  </link>
  <joint name="mf_j2" type="revolute">
    <parent link="mf_proximal"/>
    <child link="mf_medial"/>
    <origin xyz="0 0 0.054" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.174" upper="1.709" effort="0.7" velocity="6.28"/>
  </joint>
  <link name="mf_distal">
    <inertial>
      <origin xyz="0 0 0.014926" rpy="0 0 0"/>
      <mass value="0.027"/>
      <inertia ixx="4.131e-06" ixy="0" ixz="0" iyy="3.821e-06" iyz="0" izz="2.066e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.008" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.016"/>
      </geometry>
      <material name="allegro_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.008" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.016"/>
      </geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.019" rpy="0 0 0"/>
      <geometry>
        <capsule radius="0.012" length="0.02"/>
      </geometry>
      <material name="allegro_white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.019" rpy="0 0 0"/>
      <geometry>
        <capsule radius="0.012" length="0.02"/>
      </geometry>
    </collision>
  </link>
  <joint name="mf_j3" type="revolute">
    <parent link="mf_medial"/>
    <child link="mf_distal"/>
    <origin xyz="0 0 0.0384" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.227" upper="1.618" effort="0.7" velocity="6.28"/>
  </joint>
  <link name="mf_tip">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="mf_tip_joint" type="fixed">
    <parent link="mf_distal"/>
    <child link="mf_tip"/>
    <origin xyz="0 0 0.0267" rpy="0 0 0"/>
  </joint>
  <link name="rf_base">
    <inertial>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <mass value="0.012"/>
      <inertia ixx="1.025e-06" ixy="0" ixz="0" iyy="6.531e-07" iyz="0" izz="1.14e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.0164"/>
      </geometry>
      <material name="allegro_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0082" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.0164"/>
      </geometry>
    </collision>
  </link>
  <joint name="rf_j0" type="revolute">
    <parent link="palm"/>
    <child link="rf_base"/>
    <origin xyz="0 -0.0435 -0.001542" rpy="0.087267 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.47" upper="0.47" effort="0.7" velocity="6.28"/>
  </joint>
  <link name="rf_proximal">
    <inertial>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <mass value="0.065"/>
      <inertia ixx="1.989e-05" ixy="0" ixz="0" iyy="1.788e-05" iyz="0" izz="6.177e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.054"/>
      </geometry>
      <material name="allegro_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.027" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.054"/>
      </geometry>
    </collision>
  </link>
  <joint name="rf_j1" type="revolute">
    <parent link="rf_base"/>
    <child link="rf_proximal"/>
    <origin xyz="0 0 0.0164" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.196" upper="1.61" effort="0.7" velocity="6.28"/>
  </joint>
  <link name="rf_medial">
    <inertial>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <mass value="0.036"/>
      <inertia ixx="6.692e-06" ixy="0" ixz="0" iyy="5.576e-06" iyz="0" izz="3.421e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.0384"/>
      </geometry>
      <material name="allegro_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0192" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.0384"/>
      </geometry>
    </collision>
  </link>
  <joint name="rf_j2" type="revolute">
    <parent link="rf_proximal"/>
    <child link="rf_medial"/>
    <origin xyz="0 0 0.054" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.174" upper="1.709" effort="0.7" velocity="6.28"/>
  </joint>
  <link name="rf_distal">
    <inertial>
      <origin xyz="0 0 0.014926" rpy="0 0 0"/>
      <mass value="0.027"/>
      <inertia ixx="4.131e-06" ixy="0" ixz="0" iyy="3.821e-06" iyz="0" izz="2.066e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.008" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.016"/>
      </geometry>
      <material name="allegro_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.008" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.016"/>
      </geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.019" rpy="0 0 0"/>
      <geometry>
        <capsule radius="0.012" length="0.02"/>
      </geometry>
      <material name="allegro_white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.019" rpy="0 0 0"/>
      <geometry>
        <capsule radius="0.012" length="0.02"/>
      </geometry>
    </collision>
  </link>
  <joint name="rf_j3" type="revolute">
    <parent link="rf_medial"/>
    <child link="rf_distal"/>
    <origin xyz="0 0 0.0384" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.227" upper="1.618" effort="0.7" velocity="6.28"/>
  </joint>
  <link name="rf_tip">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="rf_tip_joint" type="fixed">
    <parent link="rf_distal"/>
    <child link="rf_tip"/>
    <origin xyz="0 0 0.0267" rpy="0 0 0"/>
  </joint>
  <link name="th_base">
    <inertial>
      <origin xyz="-0.0179 0.009 0.0145" rpy="0 0 0"/>
      <mass value="0.018"/>
      <inertia ixx="4.839e-06" ixy="0" ixz="0" iyy="5.028e-06" iyz="0" izz="3.656e-06"/>
    </inertial>
    <visual>
      <origin xyz="-0.0179 0.009 0.0145" rpy="0 0 0"/>
      <geometry>
        <box size="0.0358 0.034 0.0455"/>
      </geometry>
      <material name="allegro_black"/>
    </visual>
    <collision>
      <origin xyz="-0.0179 0.009 0.0145" rpy="0 0 0"/>
      <geometry>
        <box size="0.0358 0.034 0.0455"/>
      </geometry>
    </collision>
  </link>
  <joint name="th_j0" type="revolute">
    <parent link="palm"/>
    <child link="th_base"/>
    <origin xyz="-0.0182 0.019333 -0.045987" rpy="-3.141593 -1.483529 1.570796"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0.263" upper="1.396" effort="0.7" velocity="6.28"/>
  </joint>
  <link name="th_proximal">
    <inertial>
      <origin xyz="0 0 0.00885" rpy="0 0 0"/>
      <mass value="0.012"/>
      <inertia ixx="1.07e-06" ixy="0" ixz="0" iyy="6.975e-07" iyz="0" izz="1.14e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.00885" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.0177"/>
      </geometry>
      <material name="allegro_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.00885" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.0177"/>
      </geometry>
    </collision>
  </link>
  <joint name="th_j1" type="revolute">
    <parent link="th_base"/>
    <child link="th_proximal"/>
    <origin xyz="-0.027 0.005 0.0399" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.105" upper="1.163" effort="0.7" velocity="6.28"/>
  </joint>
  <link name="th_medial">
    <inertial>
      <origin xyz="0 0 0.0257" rpy="0 0 0"/>
      <mass value="0.038"/>
      <inertia ixx="1.076e-05" ixy="0" ixz="0" iyy="9.583e-06" iyz="0" izz="3.611e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0257" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.0514"/>
      </geometry>
      <material name="allegro_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0257" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.0514"/>
      </geometry>
    </collision>
  </link>
  <joint name="th_j2" type="revolute">
    <parent link="th_proximal"/>
    <child link="th_medial"/>
    <origin xyz="0 0 0.0177" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.189" upper="1.644" effort="0.7" velocity="6.28"/>
  </joint>
  <link name="th_distal">
    <inertial>
      <origin xyz="0 0 0.021559" rpy="0 0 0"/>
      <mass value="0.056"/>
      <inertia ixx="1.221e-05" ixy="0" ixz="0" iyy="1.1e-05" iyz="0" izz="4.808e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.0157" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.0314"/>
      </geometry>
      <material name="allegro_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.0157" rpy="0 0 0"/>
      <geometry>
        <box size="0.0196 0.0275 0.0314"/>
      </geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.035" rpy="0 0 0"/>
      <geometry>
        <capsule radius="0.012" length="0.016"/>
      </geometry>
      <material name="allegro_white"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.035" rpy="0 0 0"/>
      <geometry>
        <capsule radius="0.012" length="0.016"/>
      </geometry>
    </collision>
  </link>
  <joint name="th_j3" type="revolute">
    <parent link="th_medial"/>
    <child link="th_distal"/>
    <origin xyz="0 0 0.0514" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.162" upper="1.719" effort="0.7" velocity="6.28"/>
  </joint>
  <link name="th_tip">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="th_tip_joint" type="fixed">
    <parent link="th_distal"/>
    <child link="th_tip"/>
    <origin xyz="0 0 0.0423" rpy="0 0 0"/>
  </joint>
  <link name="palm_center">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="palm_center_joint" type="fixed">
    <parent link="palm"/>
    <child link="palm_center"/>
    <origin xyz="0.025 0 -0.0475" rpy="0 0 0"/>
  </joint>
</robot>
