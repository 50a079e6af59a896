"""A byte-faithful mock of a bus of Dynamixel RX-64 servos (pure core + a pty server thread)."""
