<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fumsnake_dynamics</name>
  <version>0.1.0</version>
  <description>
    The paper's Gibbs-Appell dynamics model of the FUM-Snake 5, the simulate and identify commands, and the dynamics node that predicts joint torques and flags over-current risk. The analyze and reindex commands of fumsnake_runs are installed here too, under the names of the contract.
  </description>
  <maintainer email="fumsnake@example.org">FUM-Snake 5 developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>fumsnake_description</exec_depend>
  <exec_depend>fumsnake_nodekit</exec_depend>
  <exec_depend>fumsnake_gait</exec_depend>
  <!-- identify reads runs; the analyze and reindex executables are fumsnake_runs' main -->
  <exec_depend>fumsnake_runs</exec_depend>
  <!-- identify: the link boards' calibration and geometry -->
  <exec_depend>fumsnake_sensors</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- python3-numba gives Ubuntu's numba; the README's pip pin numba==0.68.1 (the version the
       model is tested with) is the one imported (user site before dist-packages) -->
  <exec_depend>python3-numba</exec_depend>
  <!-- analyze / reindex / identify read bags through fumsnake_runs: its package.xml names
       the README's pip pins (rosbags, mcap, lz4, backports.zstd) -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- MuJoCo (pip mujoco==4.0.1; rosdep's python3-mujoco-pip is unpinned): the independent
       engine of the model tests -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
