<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fumsnake_runs</name>
  <version>0.1.0</version>
  <description>
    A recorded run of the FUM-Snake 5 stack: its rosbag2 bag written, read whatever state it
    is in, recovered, rewritten (reindex) and analysed (figures, plots, the mock bus's ground truth). Pure: no rclpy; needs
    no ROS installation.
  </description>
  <maintainer email="fumsnake@example.org">FUM-Snake 5 developers</maintainer>
  <license>Apache-2.0</license>

  <!-- the topics' names -->
  <exec_depend>fumsnake_description</exec_depend>
  <!-- the summary's levels and start-up grading -->
  <exec_depend>fumsnake_nodekit</exec_depend>
  <!-- analyze's ground truth: the mock bus's goal-write file, read through rx64 -->
  <exec_depend>fumsnake_driver</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- analyze / reindex (and identify, run_plant, the recorder through them) read and write
       rosbag2 bags with rosbags==0.11.9 and mcap==1.6.0, damaged chunks with lz4 and
       backports.zstd: pip pins of the README (no apt package; rosdep's python3-rosbags-pip is
       unpinned) -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
