<?xml version="1.0"?>
<!--
  Allegro Hand v4, right, authored for dex from the published kinematics of the Wonik Allegro hand
  (allegro_hand_description URDF and the MuJoCo model derived from it). Units: m, kg, rad.

  Frames: `palm` is the root; fingers point along its +z, the palm face is toward +x and its back
  toward -x. Each finger is <f>_base -> <f>_proximal -> <f>_medial -> <f>_distal with joints
  <f>_j0..<f>_j3 (order ff, mf, rf, th); <f>_tip is a fixed, massless frame at the fingertip point
  used for rewards. `palm_center` is DexArt's reward frame: on the palm's centre line, 1.4 cm in
  front of the palm face.

  Collision: one box per link (centre and half-extents as published) and a capsule fingertip on
  each distal link; visuals are the same primitives. Inertias are those of the boxes (distal links:
  box plus a solid capsule of the fingertip's 0.017 kg). Effort 0.7 N*m is the hand's motor cap.
  The palm overlaps each finger base and the thumb proximal by design: a loader must exclude
  those pairs from self-collision.
-->
<robot name="allegro_right">
  <material name="allegro_black">
    <color rgba="0.2 0.2 0.2 1"/>
  </material>
  <material name="allegro_white">
    <color rgba="0.9 0.9 0.9 1"/>
  </material>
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
