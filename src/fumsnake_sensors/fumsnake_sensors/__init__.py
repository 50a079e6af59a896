"""fumsnake_sensors."""
