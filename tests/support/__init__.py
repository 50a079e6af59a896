"""Test support: ROS environment, the colcon-built workspace, node processes."""
