<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fumsnake_sensors</name>
  <version>0.1.0</version>
  <description>
    FUM-Snake 5 link boards (load cells, IR rangers) and head camera as standard ROS 2 data, with mock boards and a mock camera.
  </description>
  <maintainer email="fumsnake@example.org">FUM-Snake 5 developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>fumsnake_description</exec_depend>
  <exec_depend>fumsnake_nodekit</exec_depend>
  <exec_depend>python3-serial</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <!-- camera_node rtsp://: PyAV (FFmpeg's RTSP client and H.264 decoder), apt python3-av.
       rosdistro has no key for it: rosdep.yaml beside this file defines one (README). -->
  <exec_depend>python3-av</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
