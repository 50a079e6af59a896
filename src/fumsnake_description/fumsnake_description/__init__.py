"""What the FUM-Snake 5 is: the robot config (schema, the one validating loader, the YAML
reader), its frames, the names of its topics (topics) and the URDF generated from it. Pure:
no rclpy."""
