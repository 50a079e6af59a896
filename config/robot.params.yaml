# ROS 2 parameter file of the real robot (fumsnake_bringup robot.launch.py). Every node reads the
# section under its name and the common `/**` section. Values left out take the node's default
# (docs/interfaces.md). Ports and the robot file come from the launch arguments.
/**:
  ros__parameters:
    robot_config: fumsnake5.yaml
gait_node:
  ros__parameters:
    rate_hz: 100.0
    autostart: true
    ramp_s: 2.0
    blend_s: 1.0
driver_node:
  ros__parameters:
    baud: 1000000
    command_timeout_s: 0.5
link_sensors_node:
  ros__parameters:
    baud: 1000000
    rate_hz: 100.0
camera_node:
  ros__parameters:
    expected_fps: 30.0
