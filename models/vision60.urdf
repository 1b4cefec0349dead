<?xml version="1.0"?>
<!--
  Ghost Robotics Vision 60, 13-link / 18-DOF point-foot model for quadhzd.

  WHERE THE NUMBERS COME FROM
  * Kinematics, masses, segment geometry and the hip-roll / hip-pitch / knee limits and
    velocities are those of the 2018 Ghost Robotics public model ("ngr", MIT (modified),
    Copyright (c) 2018 Ghost Robotics, authors Avik De and Tom Jacobs), as redistributed in
    bulletphysics/bullet3, examples/pybullet/gym/pybullet_data/quadruped/vision60.urdf
    (git blob 31ebe9e7; added in bullet3 commit 3acac372, 2019-03-15).
  * Segment-midpoint COMs and the x-axis lower-leg cylinder inertia follow the fixes in
    borglab/GTDynamics urdfs/vision60.urdf ("ngr_simple", BSD-2, Georgia Tech).
  * The joint-torque bound 50 N*m is the paper's ||u||_inf <= 50 (Vision 60 HZD paper, C3).
  This file was written from those numbers; no text was copied from either file.

  WHAT WE CHANGED, AND WHY
  1. Names: robot "vision60"; links body, {LEG}_hip/_upper/_lower/_foot; joints
     {LEG}_hip_roll/_hip_pitch/_knee, legs in the order FL, FR, RL, RR (the public file
     uses numbers 0..11 with leg order FL, RL, FR, RR). Pinocchio orders the joints
     FL, FR, RL, RR (its URDF parser visits sibling joints by name, which is also the
     order they are written here).
  2. Toes dropped: the public 0.15 kg sphere toes are replaced by massless foot frames
     ({LEG}_foot, fixed joint {LEG}_foot_joint, no inertial) at the toe centre
     (0.28, 0, -0.0461) in the lower-leg frame. These are the point feet / contact frames
     of the paper's 13-link model. Total mass 12 + 4*(2.75 + 0.625 + 0.2) = 26.3 kg
     (paper: 26 kg; 26.9 kg with the toes).
  3. COMs: the public file has no inertial origins, so every COM sits on a joint axis.
     Here each COM is at its segment's geometric centre (the public file's own visual
     origins): hip pod (0, -0.039, 0) on left legs / (0, +0.039, 0) on right legs,
     upper (-0.125, 0, 0), lower (0.14, 0, -0.0355). Body unchanged (0, 0, 0).
  4. Inertias recomputed from each segment's geometry, about its COM, in the link frame:
       uniform box a x b x c (extents along x, y, z):
         Ixx = m (b^2 + c^2)/12,  Iyy = m (a^2 + c^2)/12,  Izz = m (a^2 + b^2)/12
       solid cylinder radius r, length L, axis along x:
         Ixx = m r^2 / 2,  Iyy = Izz = m (3 r^2 + L^2)/12
     body  box 0.88 x 0.25 x 0.19, 12 kg      -> same as the public file (already exact)
     hip   box 0.195 x 0.17 x 0.1, 2.75 kg    -> Iyy 0.0110057292 (the public 0.0100573
                                                 does not match its own box; it looks
                                                 like a mis-typed 0.0110057)
     upper box 0.25 x 0.044 x 0.06, 0.625 kg  -> Ixx 0.000288333333, Iyy 0.00344270833,
                                                 Izz 0.00335604167 (public 0.0003125 /
                                                 0.0040625 / 0.0040625 do not match this box)
     lower cylinder r 0.011, L 0.28, 0.2 kg   -> small moment on x (the cylinder axis);
                                                 the public file had it on z
     All products of inertia are 0, so left/right mirroring is exact.
  5. Effort limit 50 N*m on every joint (the paper's torque bound; the public 375 / 87.5
     are simulation values). Velocity limits kept (8.6 / 30 / 30 rad/s), damping and
     friction 0.
  6. Collision geometry: only a 0.02 m sphere on each foot link (MuJoCo contact); the
     public body/leg collision boxes are removed. Note that in MuJoCo the sphere surface,
     not the foot frame, touches the ground, so a MuJoCo stance sits 0.02 m higher than
     the point-foot model. Visuals are simple primitives for viewers.
  7. Right legs are exact mirror images (y -> -y) of the left legs: joint placements,
     COMs and (diagonal) inertias. The public file already mirrors its hip-pod visual.
  8. The <mujoco> element below holds MuJoCo compiler options (urdfdom/pinocchio ignore it).
     Without it MuJoCo fuses the fixed foot bodies into the lower legs, adds 0.034 kg per
     foot sphere, and fuses "body" into the world. Even with it, MuJoCo's URDF import
     welds "body" to the world: add a free joint (e.g. through mujoco.MjSpec) to simulate
     the floating base.
  Not adopted from GTDynamics: continuous (unlimited) joints, its hip-pitch/knee rpy
  standing offsets, and its foot at (0.28, 0, 0).

  CONVENTIONS
  Body frame: x forward, y left, z up, at the body box centre. At q = 0 the leg is folded:
  upper leg along -x of the hip frame, lower leg folded back along +x. Hip pitch axis is
  (0, -1, 0), so a positive hip-pitch angle swings the upper leg down; knee axis (0, 1, 0),
  knee straight at pi.

  NOMINAL STANDING POSE (checked with pinocchio, tests/test_vision60_model.py)
  Body frame at z = 0.40 m, level; every leg: hip_roll = 0, hip_pitch = 0.7893 rad,
  knee = 1.5275 rad. Each foot is then directly below its hip-pitch axis, at
  body (+/-0.325, +/-0.2255) and z = 0.
-->
<robot name="vision60">
  <!-- MuJoCo-only compiler options (urdfdom / pinocchio ignore this element):
       keep the massless foot bodies (fusestatic false) so contacts keep their names, drop
       visual-only geoms, and do not add mass from the foot spheres (inertiafromgeom false). -->
  <mujoco>
    <compiler discardvisual="true" fusestatic="false" inertiafromgeom="false"/>
  </mujoco>
  <material name="gray"><color rgba="0.5 0.5 0.5 0.8"/></material>
  <material name="red"><color rgba="0.8 0.0 0.2 1.0"/></material>
  <material name="purple"><color rgba="0.5 0.0 0.5 1.0"/></material>
  <material name="blue"><color rgba="0.0 0.0 0.8 1.0"/></material>
  <material name="black"><color rgba="0.0 0.0 0.0 1.0"/></material>
  <material name="darkgray"><color rgba="0.3 0.3 0.3 1.0"/></material>

  <!-- Body: uniform box 0.88 x 0.25 x 0.19 m, 12 kg, COM at the frame origin.
       Ixx = 12 (0.25^2 + 0.19^2)/12, Iyy = 12 (0.88^2 + 0.19^2)/12, Izz = 12 (0.88^2 + 0.25^2)/12 -->
  <link name="body">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="12"/>
      <inertia ixx="0.0986" ixy="0" ixz="0" iyy="0.8105" iyz="0" izz="0.8369"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.88 0.25 0.19"/></geometry>
      <material name="gray"/>
    </visual>
  </link>

  <!-- ===== FL (front-left) ===== -->
  <joint name="FL_hip_roll" type="revolute">
    <parent link="body"/>
    <child link="FL_hip"/>
    <origin xyz="0.325 0.1575 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.43" upper="0.43" velocity="8.6" effort="50"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <!-- Hip pod: uniform box 0.195 x 0.17 x 0.1 m (x, y, z), 2.75 kg, centred at
       (0, -0.039, 0) (inboard of the hip-roll joint origin; left leg).
       Ixx = 2.75 (0.17^2 + 0.1^2)/12, Iyy = 2.75 (0.195^2 + 0.1^2)/12, Izz = 2.75 (0.195^2 + 0.17^2)/12 -->
  <link name="FL_hip">
    <inertial>
      <origin xyz="0 -0.039 0" rpy="0 0 0"/>
      <mass value="2.75"/>
      <inertia ixx="0.00891458333" ixy="0" ixz="0" iyy="0.0110057292" iyz="0" izz="0.0153369792"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.039 0" rpy="0 0 0"/>
      <geometry><box size="0.195 0.17 0.1"/></geometry>
      <material name="red"/>
    </visual>
  </link>
  <joint name="FL_hip_pitch" type="revolute">
    <parent link="FL_hip"/>
    <child link="FL_upper"/>
    <origin xyz="0 0.068 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14159265359" upper="3.14159265359" velocity="30" effort="50"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <!-- Upper leg: uniform box 0.25 x 0.044 x 0.06 m, 0.625 kg, centred at (-0.125, 0, 0).
       Ixx = 0.625 (0.044^2 + 0.06^2)/12, Iyy = 0.625 (0.25^2 + 0.06^2)/12, Izz = 0.625 (0.25^2 + 0.044^2)/12 -->
  <link name="FL_upper">
    <inertial>
      <origin xyz="-0.125 0 0" rpy="0 0 0"/>
      <mass value="0.625"/>
      <inertia ixx="0.000288333333" ixy="0" ixz="0" iyy="0.00344270833" iyz="0" izz="0.00335604167"/>
    </inertial>
    <visual>
      <origin xyz="-0.125 0 0" rpy="0 0 0"/>
      <geometry><box size="0.25 0.044 0.06"/></geometry>
      <material name="blue"/>
    </visual>
  </link>
  <joint name="FL_knee" type="revolute">
    <parent link="FL_upper"/>
    <child link="FL_lower"/>
    <origin xyz="-0.25 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="3.14159265359" velocity="30" effort="50"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <!-- Lower leg: solid cylinder r = 0.011 m, L = 0.28 m, axis along x, 0.2 kg, centred at (0.14, 0, -0.0355).
       Ixx = 0.2 * 0.011^2 / 2, Iyy = Izz = 0.2 (3 * 0.011^2 + 0.28^2)/12
       (the URDF cylinder axis is local z, hence the visual's pitch of pi/2) -->
  <link name="FL_lower">
    <inertial>
      <origin xyz="0.14 0 -0.0355" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="1.21e-05" ixy="0" ixz="0" iyy="0.00131271667" iyz="0" izz="0.00131271667"/>
    </inertial>
    <visual>
      <origin xyz="0.14 0 -0.0355" rpy="0 1.5707963268 0"/>
      <geometry><cylinder radius="0.011" length="0.28"/></geometry>
      <material name="black"/>
    </visual>
  </link>
  <joint name="FL_foot_joint" type="fixed">
    <parent link="FL_lower"/>
    <child link="FL_foot"/>
    <origin xyz="0.28 0 -0.0461" rpy="0 0 0"/>
  </joint>
  <!-- Point foot / contact frame: massless, no inertial element. -->
  <link name="FL_foot">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.02"/></geometry>
      <material name="darkgray"/>
    </visual>
    <collision name="FL_foot">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.02"/></geometry>
    </collision>
  </link>

  <!-- ===== FR (front-right) ===== -->
  <joint name="FR_hip_roll" type="revolute">
    <parent link="body"/>
    <child link="FR_hip"/>
    <origin xyz="0.325 -0.1575 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.43" upper="0.43" velocity="8.6" effort="50"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <!-- Hip pod: uniform box 0.195 x 0.17 x 0.1 m (x, y, z), 2.75 kg, centred at
       (0, 0.039, 0) (inboard of the hip-roll joint origin; right leg).
       Ixx = 2.75 (0.17^2 + 0.1^2)/12, Iyy = 2.75 (0.195^2 + 0.1^2)/12, Izz = 2.75 (0.195^2 + 0.17^2)/12 -->
  <link name="FR_hip">
    <inertial>
      <origin xyz="0 0.039 0" rpy="0 0 0"/>
      <mass value="2.75"/>
      <inertia ixx="0.00891458333" ixy="0" ixz="0" iyy="0.0110057292" iyz="0" izz="0.0153369792"/>
    </inertial>
    <visual>
      <origin xyz="0 0.039 0" rpy="0 0 0"/>
      <geometry><box size="0.195 0.17 0.1"/></geometry>
      <material name="red"/>
    </visual>
  </link>
  <joint name="FR_hip_pitch" type="revolute">
    <parent link="FR_hip"/>
    <child link="FR_upper"/>
    <origin xyz="0 -0.068 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14159265359" upper="3.14159265359" velocity="30" effort="50"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <!-- Upper leg: uniform box 0.25 x 0.044 x 0.06 m, 0.625 kg, centred at (-0.125, 0, 0).
       Ixx = 0.625 (0.044^2 + 0.06^2)/12, Iyy = 0.625 (0.25^2 + 0.06^2)/12, Izz = 0.625 (0.25^2 + 0.044^2)/12 -->
  <link name="FR_upper">
    <inertial>
      <origin xyz="-0.125 0 0" rpy="0 0 0"/>
      <mass value="0.625"/>
      <inertia ixx="0.000288333333" ixy="0" ixz="0" iyy="0.00344270833" iyz="0" izz="0.00335604167"/>
    </inertial>
    <visual>
      <origin xyz="-0.125 0 0" rpy="0 0 0"/>
      <geometry><box size="0.25 0.044 0.06"/></geometry>
      <material name="blue"/>
    </visual>
  </link>
  <joint name="FR_knee" type="revolute">
    <parent link="FR_upper"/>
    <child link="FR_lower"/>
    <origin xyz="-0.25 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="3.14159265359" velocity="30" effort="50"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <!-- Lower leg: solid cylinder r = 0.011 m, L = 0.28 m, axis along x, 0.2 kg, centred at (0.14, 0, -0.0355).
       Ixx = 0.2 * 0.011^2 / 2, Iyy = Izz = 0.2 (3 * 0.011^2 + 0.28^2)/12
       (the URDF cylinder axis is local z, hence the visual's pitch of pi/2) -->
  <link name="FR_lower">
    <inertial>
      <origin xyz="0.14 0 -0.0355" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="1.21e-05" ixy="0" ixz="0" iyy="0.00131271667" iyz="0" izz="0.00131271667"/>
    </inertial>
    <visual>
      <origin xyz="0.14 0 -0.0355" rpy="0 1.5707963268 0"/>
      <geometry><cylinder radius="0.011" length="0.28"/></geometry>
      <material name="black"/>
    </visual>
  </link>
  <joint name="FR_foot_joint" type="fixed">
    <parent link="FR_lower"/>
    <child link="FR_foot"/>
    <origin xyz="0.28 0 -0.0461" rpy="0 0 0"/>
  </joint>
  <!-- Point foot / contact frame: massless, no inertial element. -->
  <link name="FR_foot">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.02"/></geometry>
      <material name="darkgray"/>
    </visual>
    <collision name="FR_foot">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.02"/></geometry>
    </collision>
  </link>

  <!-- ===== RL (rear-left) ===== -->
  <joint name="RL_hip_roll" type="revolute">
    <parent link="body"/>
    <child link="RL_hip"/>
    <origin xyz="-0.325 0.1575 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.43" upper="0.43" velocity="8.6" effort="50"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <!-- Hip pod: uniform box 0.195 x 0.17 x 0.1 m (x, y, z), 2.75 kg, centred at
       (0, -0.039, 0) (inboard of the hip-roll joint origin; left leg).
       Ixx = 2.75 (0.17^2 + 0.1^2)/12, Iyy = 2.75 (0.195^2 + 0.1^2)/12, Izz = 2.75 (0.195^2 + 0.17^2)/12 -->
  <link name="RL_hip">
    <inertial>
      <origin xyz="0 -0.039 0" rpy="0 0 0"/>
      <mass value="2.75"/>
      <inertia ixx="0.00891458333" ixy="0" ixz="0" iyy="0.0110057292" iyz="0" izz="0.0153369792"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.039 0" rpy="0 0 0"/>
      <geometry><box size="0.195 0.17 0.1"/></geometry>
      <material name="purple"/>
    </visual>
  </link>
  <joint name="RL_hip_pitch" type="revolute">
    <parent link="RL_hip"/>
    <child link="RL_upper"/>
    <origin xyz="0 0.068 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14159265359" upper="3.14159265359" velocity="30" effort="50"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <!-- Upper leg: uniform box 0.25 x 0.044 x 0.06 m, 0.625 kg, centred at (-0.125, 0, 0).
       Ixx = 0.625 (0.044^2 + 0.06^2)/12, Iyy = 0.625 (0.25^2 + 0.06^2)/12, Izz = 0.625 (0.25^2 + 0.044^2)/12 -->
  <link name="RL_upper">
    <inertial>
      <origin xyz="-0.125 0 0" rpy="0 0 0"/>
      <mass value="0.625"/>
      <inertia ixx="0.000288333333" ixy="0" ixz="0" iyy="0.00344270833" iyz="0" izz="0.00335604167"/>
    </inertial>
    <visual>
      <origin xyz="-0.125 0 0" rpy="0 0 0"/>
      <geometry><box size="0.25 0.044 0.06"/></geometry>
      <material name="blue"/>
    </visual>
  </link>
  <joint name="RL_knee" type="revolute">
    <parent link="RL_upper"/>
    <child link="RL_lower"/>
    <origin xyz="-0.25 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="3.14159265359" velocity="30" effort="50"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <!-- Lower leg: solid cylinder r = 0.011 m, L = 0.28 m, axis along x, 0.2 kg, centred at (0.14, 0, -0.0355).
       Ixx = 0.2 * 0.011^2 / 2, Iyy = Izz = 0.2 (3 * 0.011^2 + 0.28^2)/12
       (the URDF cylinder axis is local z, hence the visual's pitch of pi/2) -->
  <link name="RL_lower">
    <inertial>
      <origin xyz="0.14 0 -0.0355" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="1.21e-05" ixy="0" ixz="0" iyy="0.00131271667" iyz="0" izz="0.00131271667"/>
    </inertial>
    <visual>
      <origin xyz="0.14 0 -0.0355" rpy="0 1.5707963268 0"/>
      <geometry><cylinder radius="0.011" length="0.28"/></geometry>
      <material name="black"/>
    </visual>
  </link>
  <joint name="RL_foot_joint" type="fixed">
    <parent link="RL_lower"/>
    <child link="RL_foot"/>
    <origin xyz="0.28 0 -0.0461" rpy="0 0 0"/>
  </joint>
  <!-- Point foot / contact frame: massless, no inertial element. -->
  <link name="RL_foot">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.02"/></geometry>
      <material name="darkgray"/>
    </visual>
    <collision name="RL_foot">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.02"/></geometry>
    </collision>
  </link>

  <!-- ===== RR (rear-right) ===== -->
  <joint name="RR_hip_roll" type="revolute">
    <parent link="body"/>
    <child link="RR_hip"/>
    <origin xyz="-0.325 -0.1575 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.43" upper="0.43" velocity="8.6" effort="50"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <!-- Hip pod: uniform box 0.195 x 0.17 x 0.1 m (x, y, z), 2.75 kg, centred at
       (0, 0.039, 0) (inboard of the hip-roll joint origin; right leg).
       Ixx = 2.75 (0.17^2 + 0.1^2)/12, Iyy = 2.75 (0.195^2 + 0.1^2)/12, Izz = 2.75 (0.195^2 + 0.17^2)/12 -->
  <link name="RR_hip">
    <inertial>
      <origin xyz="0 0.039 0" rpy="0 0 0"/>
      <mass value="2.75"/>
      <inertia ixx="0.00891458333" ixy="0" ixz="0" iyy="0.0110057292" iyz="0" izz="0.0153369792"/>
    </inertial>
    <visual>
      <origin xyz="0 0.039 0" rpy="0 0 0"/>
      <geometry><box size="0.195 0.17 0.1"/></geometry>
      <material name="purple"/>
    </visual>
  </link>
  <joint name="RR_hip_pitch" type="revolute">
    <parent link="RR_hip"/>
    <child link="RR_upper"/>
    <origin xyz="0 -0.068 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-3.14159265359" upper="3.14159265359" velocity="30" effort="50"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <!-- Upper leg: uniform box 0.25 x 0.044 x 0.06 m, 0.625 kg, centred at (-0.125, 0, 0).
       Ixx = 0.625 (0.044^2 + 0.06^2)/12, Iyy = 0.625 (0.25^2 + 0.06^2)/12, Izz = 0.625 (0.25^2 + 0.044^2)/12 -->
  <link name="RR_upper">
    <inertial>
      <origin xyz="-0.125 0 0" rpy="0 0 0"/>
      <mass value="0.625"/>
      <inertia ixx="0.000288333333" ixy="0" ixz="0" iyy="0.00344270833" iyz="0" izz="0.00335604167"/>
    </inertial>
    <visual>
      <origin xyz="-0.125 0 0" rpy="0 0 0"/>
      <geometry><box size="0.25 0.044 0.06"/></geometry>
      <material name="blue"/>
    </visual>
  </link>
  <joint name="RR_knee" type="revolute">
    <parent link="RR_upper"/>
    <child link="RR_lower"/>
    <origin xyz="-0.25 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="0" upper="3.14159265359" velocity="30" effort="50"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <!-- Lower leg: solid cylinder r = 0.011 m, L = 0.28 m, axis along x, 0.2 kg, centred at (0.14, 0, -0.0355).
       Ixx = 0.2 * 0.011^2 / 2, Iyy = Izz = 0.2 (3 * 0.011^2 + 0.28^2)/12
       (the URDF cylinder axis is local z, hence the visual's pitch of pi/2) -->
  <link name="RR_lower">
    <inertial>
      <origin xyz="0.14 0 -0.0355" rpy="0 0 0"/>
      <mass value="0.2"/>
      <inertia ixx="1.21e-05" ixy="0" ixz="0" iyy="0.00131271667" iyz="0" izz="0.00131271667"/>
    </inertial>
    <visual>
      <origin xyz="0.14 0 -0.0355" rpy="0 1.5707963268 0"/>
      <geometry><cylinder radius="0.011" length="0.28"/></geometry>
      <material name="black"/>
    </visual>
  </link>
  <joint name="RR_foot_joint" type="fixed">
    <parent link="RR_lower"/>
    <child link="RR_foot"/>
    <origin xyz="0.28 0 -0.0461" rpy="0 0 0"/>
  </joint>
  <!-- Point foot / contact frame: massless, no inertial element. -->
  <link name="RR_foot">
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.02"/></geometry>
      <material name="darkgray"/>
    </visual>
    <collision name="RR_foot">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.02"/></geometry>
    </collision>
  </link>
</robot>
