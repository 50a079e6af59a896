# ROS 2 parameter file of the simulated robot (fumsnake_bringup sim.launch.py, scripts/run_sim):
# the real robot's nodes, unchanged, pointed at the mock hardware.
/**:
  ros__parameters:
    robot_config: fumsnake5.yaml
gait_node:
  ros__parameters:
    rate_hz: 100.0
    autostart: true
    ramp_s: 2.0
    blend_s: 1.0
plant:
  ros__parameters:
    port: /dev/shm/fumsnake_plant
    scene: sim_scene.yaml
mock_bus:
  ros__parameters:
    plant_port: /dev/shm/fumsnake_plant
    port: /tmp/fumsnake_servo_bus
    baud: 1000000
    wire_timing: true
driver_node:
  ros__parameters:
    port: /tmp/fumsnake_servo_bus
    baud: 1000000
    command_timeout_s: 0.5
mock_link_boards:
  ros__parameters:
    plant_port: /dev/shm/fumsnake_plant
    scene: sim_scene.yaml
    port_link: /tmp/fumsnake_link_boards
link_sensors_node:
  ros__parameters:
    port: /tmp/fumsnake_link_boards
    rate_hz: 100.0
mock_camera:
  ros__parameters:
    port: 8080
camera_node:
  ros__parameters:
    url: http://127.0.0.1:8080/stream
    expected_fps: 30.0
