# ROS 2 parameter file for gait_node (ros2 run fumsnake_gait gait_node --ros-args
# --params-file config/gait_node.yaml). Wave parameters left out here come from the preset.
/**:
  ros__parameters:
    robot_config: fumsnake5.yaml
    rate_hz: 100.0
    autostart: true
    ramp_s: 2.0
    blend_s: 1.0
    gait: sidewinding
