"""Identification of the model's ground (pure: no rclpy): replay a recorded run's commands
through the compiled model, compare with what the robot measured, fit k, d, C_t, C_n and the
Coulomb coefficients by robust weighted least squares (docs/dynamics.md, "Identification")."""
