<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fumsnake_description</name>
  <version>0.1.0</version>
  <description>
    What the FUM-Snake 5 is: the robot configuration files (config/), their schema and the one
    validating loader every other fumsnake package reads them through.
  </description>
  <maintainer email="fumsnake@example.org">FUM-Snake 5 developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
