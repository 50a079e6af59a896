<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fumsnake_nodekit</name>
  <version>0.1.0</version>
  <description>
    What every FUM-Snake 5 node is built from: the parameter schema engine and its ROS side,
    the Jazzy main loop and diagnostics, levels, start-up grading, pacing, the command-source
    filter, fixed-layout publishing, child processes, OS scheduling and the simulated robot's
    plant port. Pure except the ros_* modules.
  </description>
  <maintainer email="fumsnake@example.org">FUM-Snake 5 developers</maintainer>
  <license>Apache-2.0</license>

  <!-- the ros_* modules: ros_node, ros_command_sources, ros_schema, ros_cdr -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <!-- plant_port -->
  <exec_depend>python3-numpy</exec_depend>
  <!-- ConfigError -->
  <exec_depend>fumsnake_description</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
