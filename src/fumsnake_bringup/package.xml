<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fumsnake_bringup</name>
  <version>0.1.0</version>
  <description>
    Bring-up of the whole FUM-Snake 5: one launch file for the real robot (robot.launch.py) and
    one for the simulated robot on mock hardware (sim.launch.py), with their parameter files.
  </description>
  <maintainer email="fumsnake@example.org">FUM-Snake 5 developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>robot_state_publisher</exec_depend>
  <exec_depend>fumsnake_description</exec_depend>
  <exec_depend>fumsnake_gait</exec_depend>
  <exec_depend>fumsnake_driver</exec_depend>
  <exec_depend>fumsnake_sensors</exec_depend>
  <exec_depend>fumsnake_dynamics</exec_depend>
  <!-- use_mock:=true / sim.launch.py start its plant (MuJoCo: an optional pip pin, README) -->
  <exec_depend>fumsnake_sim</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
