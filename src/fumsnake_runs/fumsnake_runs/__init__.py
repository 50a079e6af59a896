"""Reading a run back from its rosbag2 and turning it into figures and plots (no rclpy)."""
