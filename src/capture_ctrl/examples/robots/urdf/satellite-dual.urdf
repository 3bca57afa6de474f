<?xml version="1.0"?>
<!-- A satellite with two 6-joint arms (capture_ctrl example; `capture-ctrl robot import`).
     Fixed joints (a camera on the bus, a flange and a tool frame on each wrist) are merged on import. -->
<robot name="satellite_dual">
  <link name="bus">
    <inertial><origin xyz="0.02 -0.01 0.05" rpy="0 0 0.1"/><mass value="480.0"/><inertia ixx="80.0" iyy="85.0" izz="78.0" ixy="0.5" ixz="-0.3" iyz="0.2"/></inertial>
  </link>
  <link name="camera">
    <inertial><origin xyz="0 0 0.05" rpy="0 0 0"/><mass value="20.0"/><inertia ixx="0.1" iyy="0.1" izz="0.1" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="camera_mount" type="fixed"><parent link="bus"/><child link="camera"/><origin xyz="0 0.9 0.8" rpy="0 0 0"/></joint>
  <link name="left_shoulder_yaw_link">
    <inertial><origin xyz="0.1 0 0" rpy="0 0 0"/><mass value="5.0"/><inertia ixx="0.02" iyy="0.03" izz="0.03" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="left_shoulder_yaw" type="revolute"><parent link="bus"/><child link="left_shoulder_yaw_link"/><origin xyz="-0.5 1.0 0" rpy="0 0 1.5707963267948966"/><axis xyz="0 0 1"/><limit lower="-3.0" upper="3.0" effort="100" velocity="2"/></joint>
  <link name="left_shoulder_pitch_link">
    <inertial><origin xyz="0.5 0 0.02" rpy="0.1 0 0"/><mass value="8.0"/><inertia ixx="0.02" iyy="0.7" izz="0.7" ixy="0" ixz="0.01" iyz="0"/></inertial>
  </link>
  <joint name="left_shoulder_pitch" type="revolute"><parent link="left_shoulder_yaw_link"/><child link="left_shoulder_pitch_link"/><origin xyz="0.2 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-3.0" upper="3.0" effort="100" velocity="2"/></joint>
  <link name="left_elbow_link">
    <inertial><origin xyz="0.45 0.01 0" rpy="0 0.05 0"/><mass value="6.0"/><inertia ixx="0.015" iyy="0.42" izz="0.42" ixy="0.002" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="left_elbow" type="revolute"><parent link="left_shoulder_pitch_link"/><child link="left_elbow_link"/><origin xyz="1.0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-3.0" upper="3.0" effort="100" velocity="2"/></joint>
  <link name="left_wrist_roll_link">
    <inertial><origin xyz="0.05 0 0" rpy="0 0 0"/><mass value="1.5"/><inertia ixx="0.003" iyy="0.003" izz="0.003" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="left_wrist_roll" type="continuous"><parent link="left_elbow_link"/><child link="left_wrist_roll_link"/><origin xyz="0.9 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/></joint>
  <link name="left_wrist_pitch_link">
    <inertial><origin xyz="0.05 0 0" rpy="0 0 0"/><mass value="1.0"/><inertia ixx="0.002" iyy="0.002" izz="0.002" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="left_wrist_pitch" type="revolute"><parent link="left_wrist_roll_link"/><child link="left_wrist_pitch_link"/><origin xyz="0.1 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-3.0" upper="3.0" effort="100" velocity="2"/></joint>
  <link name="left_tool_roll_link">
    <inertial><origin xyz="0.03 0 0" rpy="0 0 0"/><mass value="0.3"/><inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="left_tool_roll" type="continuous"><parent link="left_wrist_pitch_link"/><child link="left_tool_roll_link"/><origin xyz="0.1 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/></joint>
  <link name="left_flange">
    <inertial><origin xyz="0.01 0 0" rpy="0 0 0"/><mass value="0.2"/><inertia ixx="0.0005" iyy="0.0005" izz="0.0005" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="left_flange_mount" type="fixed"><parent link="left_tool_roll_link"/><child link="left_flange"/><origin xyz="0.05 0 0" rpy="0 0 0"/></joint>
  <link name="left_tool"/>
  <joint name="left_tool_frame" type="fixed"><parent link="left_flange"/><child link="left_tool"/><origin xyz="0.1 0 0" rpy="0 0 0"/></joint>
  <link name="right_shoulder_yaw_link">
    <inertial><origin xyz="0.1 0 0" rpy="0 0 0"/><mass value="5.0"/><inertia ixx="0.02" iyy="0.03" izz="0.03" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="right_shoulder_yaw" type="revolute"><parent link="bus"/><child link="right_shoulder_yaw_link"/><origin xyz="0.5 1.0 0" rpy="0 0 1.5707963267948966"/><axis xyz="0 0 1"/><limit lower="-3.0" upper="3.0" effort="100" velocity="2"/></joint>
  <link name="right_shoulder_pitch_link">
    <inertial><origin xyz="0.5 0 0.02" rpy="0.1 0 0"/><mass value="8.0"/><inertia ixx="0.02" iyy="0.7" izz="0.7" ixy="0" ixz="0.01" iyz="0"/></inertial>
  </link>
  <joint name="right_shoulder_pitch" type="revolute"><parent link="right_shoulder_yaw_link"/><child link="right_shoulder_pitch_link"/><origin xyz="0.2 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-3.0" upper="3.0" effort="100" velocity="2"/></joint>
  <link name="right_elbow_link">
    <inertial><origin xyz="0.45 0.01 0" rpy="0 0.05 0"/><mass value="6.0"/><inertia ixx="0.015" iyy="0.42" izz="0.42" ixy="0.002" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="right_elbow" type="revolute"><parent link="right_shoulder_pitch_link"/><child link="right_elbow_link"/><origin xyz="1.0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-3.0" upper="3.0" effort="100" velocity="2"/></joint>
  <link name="right_wrist_roll_link">
    <inertial><origin xyz="0.05 0 0" rpy="0 0 0"/><mass value="1.5"/><inertia ixx="0.003" iyy="0.003" izz="0.003" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="right_wrist_roll" type="continuous"><parent link="right_elbow_link"/><child link="right_wrist_roll_link"/><origin xyz="0.9 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/></joint>
  <link name="right_wrist_pitch_link">
    <inertial><origin xyz="0.05 0 0" rpy="0 0 0"/><mass value="1.0"/><inertia ixx="0.002" iyy="0.002" izz="0.002" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="right_wrist_pitch" type="revolute"><parent link="right_wrist_roll_link"/><child link="right_wrist_pitch_link"/><origin xyz="0.1 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/><limit lower="-3.0" upper="3.0" effort="100" velocity="2"/></joint>
  <link name="right_tool_roll_link">
    <inertial><origin xyz="0.03 0 0" rpy="0 0 0"/><mass value="0.3"/><inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="right_tool_roll" type="continuous"><parent link="right_wrist_pitch_link"/><child link="right_tool_roll_link"/><origin xyz="0.1 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/></joint>
  <link name="right_flange">
    <inertial><origin xyz="0.01 0 0" rpy="0 0 0"/><mass value="0.2"/><inertia ixx="0.0005" iyy="0.0005" izz="0.0005" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="right_flange_mount" type="fixed"><parent link="right_tool_roll_link"/><child link="right_flange"/><origin xyz="0.05 0 0" rpy="0 0 0"/></joint>
  <link name="right_tool"/>
  <joint name="right_tool_frame" type="fixed"><parent link="right_flange"/><child link="right_tool"/><origin xyz="0.1 0 0" rpy="0 0 0"/></joint>
</robot>
