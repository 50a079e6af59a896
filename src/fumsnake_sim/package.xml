<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fumsnake_sim</name>
  <version>0.1.0</version>
  <description>
    The simulated FUM-Snake 5's physics: one MuJoCo world (the robot of the robot config, its RX-64 servos, the floor, the scene's bodies) behind the mock servo bus and the mock link boards, and the ground truth it publishes. On the robot only for sim.launch.py (optional: MuJoCo is a pip pin of the README).
  </description>
  <maintainer email="fumsnake@example.org">FUM-Snake 5 developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>fumsnake_description</exec_depend>
  <exec_depend>fumsnake_nodekit</exec_depend>
  <exec_depend>fumsnake_sensors</exec_depend>
  <exec_depend>fumsnake_gait</exec_depend>
  <exec_depend>fumsnake_dynamics</exec_depend>
  <!-- the RX-64's units (rx64): the servo law's factory registers, the bag's Present Load -->
  <exec_depend>fumsnake_driver</exec_depend>
  <!-- run_plant's bag (offline_bag) -->
  <exec_depend>fumsnake_runs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- python3-numba: see fumsnake_dynamics/package.xml (pip numba==0.68.1 is imported) -->
  <exec_depend>python3-numba</exec_depend>
  <!-- run_plant's bag: rosbags==0.11.9, a pip pin of the README (see fumsnake_runs) -->
  <!-- MuJoCo: the README's optional pip pin mujoco==4.0.1 (rosdep has only the unpinned
       python3-mujoco-pip; the plant is validated against 4.0.1) -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
