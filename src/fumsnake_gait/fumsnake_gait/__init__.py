"""fumsnake_gait."""
