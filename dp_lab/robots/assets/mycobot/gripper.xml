<?xml version="1.0" ?>
<!--
  A small parallel gripper for the myCobot 280, written with primitive geoms for dp_lab.

  Two fingers slide along the hand's y axis (as on robosuite's Panda gripper), each 0 to 30 mm. The
  inner faces of the finger pads are 1 mm from the centre when closed and 31 mm when open: the
  opening is 2 to 62 mm. Elephant Robotics' adaptive gripper opens about 0 to 45 mm; this one is wider
  so it closes over robosuite Lift's 40-44 mm cube even when turned up to about 30 degrees from a face.
  The grip site is 64 mm out from the flange, 12 mm above the fingertips. Mass 0.06 kg.
-->
<mujoco model="mycobot_gripper">
  <compiler angle="radian" inertiagrouprange="0 0" autolimits="true"/>
  <actuator>
    <position name="gripper_finger_left" joint="finger_joint_left" ctrllimited="true" ctrlrange="0 0.03" kp="300" forcelimited="true" forcerange="-8 8"/>
    <position name="gripper_finger_right" joint="finger_joint_right" ctrllimited="true" ctrlrange="-0.03 0" kp="300" forcelimited="true" forcerange="-8 8"/>
  </actuator>
  <asset>
    <material name="grip_dark" specular="0.3" shininess="0.3" rgba="0.15 0.15 0.16 1"/>
    <material name="grip_grey" specular="0.3" shininess="0.3" rgba="0.55 0.55 0.58 1"/>
  </asset>
  <worldbody>
    <body name="right_gripper" pos="0 0 0">
      <site name="ft_frame" pos="0 0 0" size="0.005" rgba="1 0 0 1" type="sphere" group="2"/>
      <geom name="adapter_visual" type="cylinder" fromto="0 0 0 0 0 0.012" size="0.019" material="grip_dark" contype="0" conaffinity="0" group="1"/>
      <geom name="adapter_collision" type="cylinder" fromto="0 0 0 0 0 0.012" size="0.019" mass="0.01" group="0"/>
      <geom name="palm_visual" type="box" size="0.016 0.041 0.01" pos="0 0 0.022" material="grip_dark" contype="0" conaffinity="0" group="1"/>
      <geom name="palm_collision" type="box" size="0.016 0.041 0.01" pos="0 0 0.022" mass="0.03" group="0"/>
      <body name="eef" pos="0 0 0.064">
        <site name="grip_site" pos="0 0 0" size="0.004" rgba="1 0 0 0.5" type="sphere" group="1"/>
        <site name="ee_x" pos="0.05 0 0" size="0.003 0.05" quat="0.707105 0 0.707108 0" rgba="1 0 0 0" type="cylinder" group="1"/>
        <site name="ee_y" pos="0 0.05 0" size="0.003 0.05" quat="0.707105 0.707108 0 0" rgba="0 1 0 0" type="cylinder" group="1"/>
        <site name="ee_z" pos="0 0 0.05" size="0.003 0.05" quat="1 0 0 0" rgba="0 0 1 0" type="cylinder" group="1"/>
        <site name="grip_site_cylinder" pos="0 0 0" size="0.003 10" rgba="0 1 0 0.3" type="cylinder" group="1"/>
      </body>
      <body name="finger_left" pos="0 0 0.032">
        <joint name="finger_joint_left" type="slide" axis="0 1 0" pos="0 0 0" limited="true" range="0 0.03" armature="0.01" damping="2" frictionloss="0.05"/>
        <geom name="finger_left_visual" type="box" size="0.009 0.004 0.022" pos="0 0.005 0.022" material="grip_grey" contype="0" conaffinity="0" group="1"/>
        <geom name="finger_left_collision" type="box" size="0.009 0.004 0.022" pos="0 0.005 0.022" mass="0.01" friction="1.5 0.05 0.0001" condim="4" solref="0.01 1" group="0"/>
      </body>
      <body name="finger_right" pos="0 0 0.032">
        <joint name="finger_joint_right" type="slide" axis="0 1 0" pos="0 0 0" limited="true" range="-0.03 0" armature="0.01" damping="2" frictionloss="0.05"/>
        <geom name="finger_right_visual" type="box" size="0.009 0.004 0.022" pos="0 -0.005 0.022" material="grip_grey" contype="0" conaffinity="0" group="1"/>
        <geom name="finger_right_collision" type="box" size="0.009 0.004 0.022" pos="0 -0.005 0.022" mass="0.01" friction="1.5 0.05 0.0001" condim="4" solref="0.01 1" group="0"/>
      </body>
    </body>
  </worldbody>
  <sensor>
    <force name="force_ee" site="ft_frame"/>
    <torque name="torque_ee" site="ft_frame"/>
  </sensor>
</mujoco>
