<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fumsnake_gait</name>
  <version>0.1.0</version>
  <description>
    Gait generation for the FUM-Snake 5: the paper's Eq. 20 travelling waves (sidewinding, lateral undulation, vertical wave, rolling, turning) with smooth start, stop and parameter blends, published as joint commands by gait_node.
  </description>
  <maintainer email="fumsnake@example.org">FUM-Snake 5 developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>fumsnake_description</exec_depend>
  <exec_depend>fumsnake_nodekit</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
