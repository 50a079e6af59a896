"""What the FUM-Snake 5 is: robot configuration schema and loader (no rclpy)."""
