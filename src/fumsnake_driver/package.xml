<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fumsnake_driver</name>
  <version>0.1.0</version>
  <description>
    Dynamixel RX-64 (Protocol 1.0) servo driver for the FUM-Snake 5 and a byte-faithful mock servo bus on a pseudo-terminal.
  </description>
  <maintainer email="fumsnake@example.org">FUM-Snake 5 developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>fumsnake_description</exec_depend>
  <exec_depend>fumsnake_nodekit</exec_depend>
  <!-- dynamixel-sdk: pip dynamixel-sdk==4.1.0 (README "On the robot"), not the rosdep key
       dynamixel_sdk: its jazzy release (ros-jazzy-dynamixel-sdk 4.0.3) does not clear the
       input before a transaction (clearPort flushes the output; 4.1.0 resets the input) and,
       on PYTHONPATH, would shadow the pinned module -->
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
