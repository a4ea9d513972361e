<?xml version="1.0" ?>
<!--
  myCobot 280 (Elephant Robotics), six revolute joints, written with primitive geoms for dp_lab.

  Kinematics: the joint origins, axes and rotations are those of Elephant Robotics' published URDF
  (elephantrobotics/mycobot_ros2, mycobot_description/urdf/mycobot_280_m5/mycobot_280_m5_adaptive_gripper.urdf):
  every joint turns about its local z; origins 0.13156 m (base to J2), 0.1104 m (upper arm), 0.096 m
  (forearm) with a 0.06462 m offset along the J4 axis, 0.07318 m and 0.0456 m (wrist). Each URDF rpy
  (fixed-axis x-y-z, R = Rz Ry Rx) is written here as the equivalent quaternion (w x y z):
      J2: rpy (0, pi/2, -pi/2)  -> 0.5 0.5 0.5 -0.5
      J4: rpy (0, 0, -pi/2)     -> 0.707107 0 0 -0.707107
      J5: rpy (pi/2, -pi/2, 0)  -> 0.5 0.5 -0.5 0.5
      J6: rpy (-pi/2, 0, 0)     -> 0.707107 -0.707107 0 0
  Joint limits (rad) from the same URDF, which match the spec sheet (J1 +-168, J2 +-135, J3 +-150,
  J4 +-145, J5 +-165, J6 +-180 deg). Torque limits +-5 N m: the "effort" of the same repository's
  Gazebo description (mycobot_gazebo, mycobot_280 xacro).

  Geoms: every primitive twice, a visual copy (group 1, no contacts, no mass) and a collision copy
  (group 0, carries the mass). Arm collision geoms use contype=2 conaffinity=1: they touch the table,
  the cube and the fingers (contype 1) but never each other, so a folded elbow cannot lock the arm.
  Masses (kg): base 0.22 (fixed), links 0.12 + 0.14 + 0.12 + 0.09 + 0.07 + 0.03 = 0.57; with the base
  0.79, and the 0.06 kg gripper 0.85 kg in all (the spec sheet's weight is about 0.85 kg).

  Joint dynamics, set on every joint: armature (kg m^2, a geared servo's reflected rotor inertia, added
  to the mass matrix), damping (N m s/rad) and frictionloss (dry friction, N m). robosuite's defaults
  for unset joints (armature 5/(i+1), frictionloss 0.1) are sized for 20 kg arms: on links of 30-140 g
  a dry friction of 0.1 N m holds the grip site 3-6 mm from the OSC goal, and with armature 0.001 a
  friction of 0.002 N m still leaves about 1 mm. With the values below OSC_POSE settles within 0.5 mm
  (measured in tests/test_mycobot.py and the numbers in dp_lab/robots/mycobot.py).
-->
<mujoco model="mycobot280">
  <compiler angle="radian" inertiagrouprange="0 0" autolimits="true"/>
  <actuator>
    <motor name="torq_j1" joint="joint1" ctrllimited="true" ctrlrange="-5 5"/>
    <motor name="torq_j2" joint="joint2" ctrllimited="true" ctrlrange="-5 5"/>
    <motor name="torq_j3" joint="joint3" ctrllimited="true" ctrlrange="-5 5"/>
    <motor name="torq_j4" joint="joint4" ctrllimited="true" ctrlrange="-5 5"/>
    <motor name="torq_j5" joint="joint5" ctrllimited="true" ctrlrange="-5 5"/>
    <motor name="torq_j6" joint="joint6" ctrllimited="true" ctrlrange="-5 5"/>
  </actuator>
  <asset>
    <material name="mc_white" specular="0.3" shininess="0.3" rgba="0.92 0.92 0.90 1"/>
    <material name="mc_grey" specular="0.3" shininess="0.3" rgba="0.35 0.35 0.38 1"/>
    <material name="mc_dark" specular="0.3" shininess="0.3" rgba="0.12 0.12 0.13 1"/>
  </asset>
  <worldbody>
    <body name="base" pos="0 0 0">
      <camera mode="fixed" name="robotview" pos="0.55 0 0.3" quat="0.653 0.271 0.271 0.653"/>
      <inertial diaginertia="0 0 0" mass="0" pos="0 0 0"/>
      <!-- link0: the fixed base, standing on whatever the robot is placed on -->
      <body name="link0" pos="0 0 0">
        <site name="right_center" pos="0 0 0" size="0.01" rgba="1 0.3 0.3 1" group="2"/>
        <geom name="link0_vis" type="box" size="0.045 0.045 0.02" pos="0 0 0.02" material="mc_dark" contype="0" conaffinity="0" group="1"/>
        <geom name="link0_col" type="box" size="0.045 0.045 0.02" pos="0 0 0.02" mass="0.17" contype="2" conaffinity="1" group="0"/>
        <geom name="link0_column_vis" type="cylinder" fromto="0 0 0.04 0 0 0.075" size="0.028" material="mc_white" contype="0" conaffinity="0" group="1"/>
        <geom name="link0_column_col" type="cylinder" fromto="0 0 0.04 0 0 0.075" size="0.028" mass="0.05" contype="2" conaffinity="1" group="0"/>
        <!-- link1: J1 turns the column about the vertical -->
        <body name="link1" pos="0 0 0.13156">
          <joint name="joint1" type="hinge" axis="0 0 1" pos="0 0 0" limited="true" range="-2.9322 2.9322" armature="0.02" damping="0.05" frictionloss="0.002"/>
          <geom name="link1_vis" type="cylinder" fromto="0 0 -0.055 0 0 -0.012" size="0.026" material="mc_white" contype="0" conaffinity="0" group="1"/>
          <geom name="link1_col" type="cylinder" fromto="0 0 -0.055 0 0 -0.012" size="0.026" mass="0.09" contype="2" conaffinity="1" group="0"/>
          <geom name="link1_servo_vis" type="cylinder" fromto="0 0.022 0 0 -0.024 0" size="0.021" material="mc_grey" contype="0" conaffinity="0" group="1"/>
          <geom name="link1_servo_col" type="cylinder" fromto="0 0.022 0 0 -0.024 0" size="0.021" mass="0.03" contype="2" conaffinity="1" group="0"/>
          <!-- link2: the upper arm; J2's axis is the local z (world -y at zero), the arm runs along local -x -->
          <body name="link2" pos="0 0 0" quat="0.5 0.5 0.5 -0.5">
            <joint name="joint2" type="hinge" axis="0 0 1" pos="0 0 0" limited="true" range="-2.3562 2.3562" armature="0.02" damping="0.05" frictionloss="0.002"/>
            <geom name="link2_vis" type="capsule" fromto="-0.02 0 0 -0.092 0 0" size="0.018" material="mc_white" contype="0" conaffinity="0" group="1"/>
            <geom name="link2_col" type="capsule" fromto="-0.02 0 0 -0.092 0 0" size="0.018" mass="0.14" contype="2" conaffinity="1" group="0"/>
            <!-- link3: the forearm, and the 0.06462 m step along the J4 axis at its far end -->
            <body name="link3" pos="-0.1104 0 0">
              <joint name="joint3" type="hinge" axis="0 0 1" pos="0 0 0" limited="true" range="-2.618 2.618" armature="0.01" damping="0.03" frictionloss="0.002"/>
              <geom name="link3_servo_vis" type="cylinder" fromto="0 0 -0.022 0 0 0.022" size="0.021" material="mc_grey" contype="0" conaffinity="0" group="1"/>
              <geom name="link3_servo_col" type="cylinder" fromto="0 0 -0.022 0 0 0.022" size="0.021" mass="0.04" contype="2" conaffinity="1" group="0"/>
              <geom name="link3_vis" type="capsule" fromto="-0.02 0 0 -0.084 0 0" size="0.016" material="mc_white" contype="0" conaffinity="0" group="1"/>
              <geom name="link3_col" type="capsule" fromto="-0.02 0 0 -0.084 0 0" size="0.016" mass="0.06" contype="2" conaffinity="1" group="0"/>
              <geom name="link3_step_vis" type="cylinder" fromto="-0.096 0 -0.012 -0.096 0 0.046" size="0.019" material="mc_white" contype="0" conaffinity="0" group="1"/>
              <geom name="link3_step_col" type="cylinder" fromto="-0.096 0 -0.012 -0.096 0 0.046" size="0.019" mass="0.02" contype="2" conaffinity="1" group="0"/>
              <!-- link4: J4, parallel to J2 and J3 (pitch of the wrist) -->
              <body name="link4" pos="-0.096 0 0.06462" quat="0.707107 0 0 -0.707107">
                <joint name="joint4" type="hinge" axis="0 0 1" pos="0 0 0" limited="true" range="-2.5307 2.5307" armature="0.005" damping="0.02" frictionloss="0.001"/>
                <geom name="link4_servo_vis" type="cylinder" fromto="0 0 -0.016 0 0 0.016" size="0.019" material="mc_grey" contype="0" conaffinity="0" group="1"/>
                <geom name="link4_servo_col" type="cylinder" fromto="0 0 -0.016 0 0 0.016" size="0.019" mass="0.04" contype="2" conaffinity="1" group="0"/>
                <geom name="link4_vis" type="capsule" fromto="0 -0.016 0 0 -0.058 0" size="0.016" material="mc_white" contype="0" conaffinity="0" group="1"/>
                <geom name="link4_col" type="capsule" fromto="0 -0.016 0 0 -0.058 0" size="0.016" mass="0.05" contype="2" conaffinity="1" group="0"/>
                <!-- link5: J5, the wrist's second axis -->
                <body name="link5" pos="0 -0.07318 0" quat="0.5 0.5 -0.5 0.5">
                  <joint name="joint5" type="hinge" axis="0 0 1" pos="0 0 0" limited="true" range="-2.8798 2.8798" armature="0.005" damping="0.02" frictionloss="0.001"/>
                  <geom name="link5_servo_vis" type="cylinder" fromto="0 0 -0.018 0 0 0.018" size="0.018" material="mc_grey" contype="0" conaffinity="0" group="1"/>
                  <geom name="link5_servo_col" type="cylinder" fromto="0 0 -0.018 0 0 0.018" size="0.018" mass="0.04" contype="2" conaffinity="1" group="0"/>
                  <geom name="link5_vis" type="capsule" fromto="0 0.014 0 0 0.03 0" size="0.016" material="mc_white" contype="0" conaffinity="0" group="1"/>
                  <geom name="link5_col" type="capsule" fromto="0 0.014 0 0 0.03 0" size="0.016" mass="0.03" contype="2" conaffinity="1" group="0"/>
                  <!-- link6: J6 turns the flange about its normal (local z, the tool axis) -->
                  <body name="link6" pos="0 0.0456 0" quat="0.707107 -0.707107 0 0">
                    <joint name="joint6" type="hinge" axis="0 0 1" pos="0 0 0" limited="true" range="-3.14159 3.14159" armature="0.002" damping="0.01" frictionloss="0.001"/>
                    <geom name="link6_vis" type="cylinder" fromto="0 0 -0.012 0 0 0" size="0.019" material="mc_dark" contype="0" conaffinity="0" group="1"/>
                    <geom name="link6_col" type="cylinder" fromto="0 0 -0.012 0 0 0" size="0.019" mass="0.03" contype="2" conaffinity="1" group="0"/>
                    <!-- right_hand: the flange face; its z points out of the tool, as on robosuite's Panda -->
                    <body name="right_hand" pos="0 0 0">
                      <camera mode="fixed" name="eye_in_hand" pos="0.035 0 0.01" quat="0 0.707108 0.707108 0" fovy="75"/>
                      <!-- the gripper is attached here -->
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
